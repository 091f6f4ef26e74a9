"""The output-folder lock and the temporary names of atomic saves: two processes on one folder never mix their files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from sb3_psgail.common.files import (
    LOCK_FILE,
    OutputInUseError,
    OutputLock,
    atomic_write_text,
    partial_path,
    remove_stale_partials,
)

ROOT = Path(__file__).resolve().parents[2]

#: a second process that takes the lock, says so, and holds it until killed
HOLDER = textwrap.dedent(
    """
    import sys, time
    from sb3_psgail.common.files import OutputLock
    lock = OutputLock(sys.argv[1], command="holder-of-the-test").acquire()
    print("locked", flush=True)
    time.sleep(60)
    """
)


def start_holder(folder: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_process_is_refused_naming_the_first_and_takes_over_once_it_is_killed(tmp_path, capsys):
    out = tmp_path / "run"
    holder = start_holder(out)
    try:
        with pytest.raises(OutputInUseError, match=rf"run is in use by another run: pid {holder.pid} on .*holder-of-the-test"):
            OutputLock(out).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)  # dies without releasing: its lock file stays, stale
        holder.wait()
    assert json.loads((out / LOCK_FILE).read_text())["pid"] == holder.pid
    with OutputLock(out) as lock:
        assert lock.previous_owner is not None and lock.previous_owner["pid"] == holder.pid
        assert f"pid {holder.pid}" in (lock.stale_note() or "")
        assert json.loads((out / LOCK_FILE).read_text())["pid"] == os.getpid()
    assert not (out / LOCK_FILE).exists()  # released: removed, so the next one starts clean
    with OutputLock(out) as lock:
        assert lock.stale_note() is None


def test_two_threads_one_lock():
    """flock is per open file: a second lock in the same process (another thread) is refused too."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        results: list[str] = []
        first = OutputLock(d, command="first").acquire()

        def second() -> None:
            try:
                OutputLock(d).acquire()
                results.append("acquired")
            except OutputInUseError as exc:
                results.append(str(exc))

        t = threading.Thread(target=second)
        t.start()
        t.join()
        first.release()
        assert len(results) == 1 and f"pid {os.getpid()}" in results[0] and "(first)" in results[0]


def test_partial_names_are_unique_and_only_dead_owners_leftovers_are_removed(tmp_path):
    target = tmp_path / "model.zip"
    a, b = partial_path(target), partial_path(target)
    assert a != b and a.parent == tmp_path and a.name.startswith(".model.zip.") and a.name.endswith(".partial")
    assert f"-{os.getpid()}-" in a.name
    # a leftover of a dead process of this host, one of a live process (this one), one of another host
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    host = a.name.split(".")[3].split("-")[0]
    stale = tmp_path / f".model.zip.{host}-{dead_pid}-deadbeef.partial"
    live = tmp_path / f".model.zip.{host}-{os.getpid()}-0badf00d.partial"
    other = tmp_path / ".model.zip.otherhost-1-12345678.partial"
    legacy = tmp_path / ".model.zip.partial"  # the name without an owner of earlier versions
    for p in (stale, live, other, legacy):
        p.write_text("x")
    assert sorted(remove_stale_partials(target)) == sorted([stale, legacy])
    assert not stale.exists() and not legacy.exists() and live.exists() and other.exists()
    atomic_write_text(target, "done")
    assert target.read_text() == "done"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([target.name, live.name, other.name])
