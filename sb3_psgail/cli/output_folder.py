"""The output folder of ``train``: checked to be writable before anything trains, locked for the whole run, and
never started over the checkpoints of an unfinished run."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from sb3_psgail.cli.config import ConfigError
from sb3_psgail.common.files import OutputInUseError, OutputLock, partial_path


def check_writable(out: Path, tensorboard: bool) -> None:
    """Create the output folders a run writes to and write a file in each, so that an unwritable ``--output`` stops
    the run before it trains, not at its first checkpoint.

    :param out: the output folder
    :param tensorboard: whether the run writes TensorBoard logs (under ``OUTPUT/tb``)
    :raises ConfigError: naming the folder that cannot be written and why
    """
    folders = [out, out / "checkpoints", *([out / "tb"] if tensorboard else [])]
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = partial_path(folder / "write-check")
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            where = f" ({exc.filename})" if exc.filename and Path(exc.filename) != folder else ""
            raise ConfigError(f"--output {out}: cannot write to {folder}: {reason}{where}") from exc


def lock_output(out: Path) -> OutputLock:
    """Take the lock of the output folder, so that no other run writes there while this one does.

    :raises ConfigError: naming the run that holds it
    """
    lock = OutputLock(out)
    try:
        lock.acquire()
    except OutputInUseError as exc:
        raise ConfigError(f"--output {exc}") from exc
    except OSError as exc:
        raise ConfigError(f"--output {out}: cannot write the lock file {lock.path}: {exc.strerror or exc}") from exc
    note = lock.stale_note()
    if note:
        print(note, file=sys.stderr)
    return lock


def check_fresh_output(out: Path) -> None:
    """Refuse to start over the checkpoints of an unfinished run; clear those of a finished one."""
    from sb3_psgail.adversarial.checkpoint import CONFIG_FILE, find_checkpoints

    found = find_checkpoints(out / "checkpoints")
    if not found:
        return
    last = found[-1]
    done = int(last.name.split("_")[1])
    try:
        total = json.loads((last / CONFIG_FILE).read_text()).get("iterations")
    except (OSError, ValueError):
        total = None
    if not isinstance(total, int) or done < total:
        raise ConfigError(
            f"{out} holds an unfinished run (iteration {done} of {total}, {last}): continue it with "
            f"'sb3-psgail train --resume {out}', or use another --output, or delete {out / 'checkpoints'} to start over"
        )
    # a finished run: its model.zip and config.json stay until this run replaces both
    shutil.rmtree(out / "checkpoints")


__all__ = ["check_fresh_output", "check_writable", "lock_output"]
