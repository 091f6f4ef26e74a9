"""Files that several processes may write: unique temporary names for atomic saves, and a lock on an output folder.

An atomic save writes a temporary file (or folder) beside its target and renames it over the target, so that a
reader sees the old version or the complete new one. The temporary name holds the host, the process id and a random
part (:func:`partial_path`), so two processes saving to the same folder never write into each other's temporary
file, and a leftover of a killed process can be told from one in use (:func:`remove_stale_partials`).

:class:`OutputLock` keeps a run's output folder to one process at a time: ``sb3-psgail train`` holds it for the whole
run (``--resume`` included), so a second run on the same ``--output`` is refused with a message naming the first.
"""

from __future__ import annotations

import datetime
import json
import os
import socket
import sys
import uuid
from pathlib import Path
from typing import Any

#: Suffix of the temporary names of atomic saves.
PARTIAL_SUFFIX = ".partial"
#: Name of the lock file an :class:`OutputLock` keeps in its folder.
LOCK_FILE = ".sb3-psgail.lock"


def _host() -> str:
    # no dots or dashes: the temporary name is split on them to find the owner
    return "".join(c if c.isalnum() else "_" for c in socket.gethostname()) or "host"


def partial_path(target: str | os.PathLike, suffix: str = PARTIAL_SUFFIX) -> Path:
    """A temporary name beside ``target``, unique to this process and call: ``.<name>.<host>-<pid>-<random><suffix>``.

    :param target: the file or folder an atomic save will rename the temporary one to
    :param suffix: ``".partial"``, or another for a second temporary name of the same save (``".old"``)
    :return: the temporary path, in the target's folder (a rename there is atomic)
    """
    target = Path(target)
    return target.with_name(f".{target.name}.{_host()}-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


def pid_alive(pid: int) -> bool:
    """Whether a process of this id runs on this host (one of another user's counts as running).

    :param pid: a process id
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:  # pragma: no cover - Windows raises OSError for an unknown pid
        return False
    return True


def remove_stale_partials(target: str | os.PathLike) -> list[Path]:
    """Remove the temporary files and folders of ``target`` left by killed processes of this host.

    Those of running processes, and of other hosts (which this one cannot check), are kept. The names without an
    owner that earlier versions used (``.<name>.partial``, ``.<name>.old``) are removed too.

    :param target: the target of atomic saves
    :return: the paths removed
    """
    import shutil

    target = Path(target)
    removed: list[Path] = []
    if not target.parent.is_dir():
        return removed
    prefix, host = f".{target.name}.", _host()
    for p in target.parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        owner, _, suffix = p.name[len(prefix) :].rpartition(".")
        parts = owner.split("-")
        legacy = owner == "" and suffix in ("partial", "old")
        if not legacy:
            if f".{suffix}" not in (PARTIAL_SUFFIX, ".old") or len(parts) != 3 or parts[0] != host or not parts[1].isdigit():
                continue
            if pid_alive(int(parts[1])):
                continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically (a temporary file of this process renamed over it).

    :param path: the file
    :param text: its content
    :return: the path
    """
    path = Path(path)
    tmp = partial_path(path)
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


class OutputInUseError(RuntimeError):
    """Another process holds the :class:`OutputLock` of a folder."""


def _try_lock(fd: int) -> bool:
    """Take an exclusive lock on an open file without waiting; the OS releases it when the process ends."""
    if sys.platform == "win32":  # pragma: no cover - no fcntl on Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _describe(info: dict[str, Any]) -> str:
    parts = [f"pid {info.get('pid', '?')} on {info.get('host', '?')}"]
    if info.get("started"):
        parts.append(f"since {info['started']}")
    if info.get("command"):
        parts.append(f"({info['command']})")
    return " ".join(parts)


class OutputLock:
    """An exclusive lock on an output folder, held from :meth:`acquire` (or ``with``) to :meth:`release`.

    The lock is an OS lock (``flock``) on ``FOLDER/.sb3-psgail.lock``, which holds the owner's pid, host, start time
    and command for the message a second process gets. The OS drops the lock when its process ends, however it ends,
    so a lock file left by a killed process is stale and the next run takes it over (with a note naming the dead
    owner). On a network file system that does not support ``flock`` across hosts, runs on different hosts are not
    kept apart.

    :param folder: the output folder (created if needed)
    :param command: what the owner runs, for the message (default: this process's command line)
    """

    def __init__(self, folder: str | os.PathLike, command: str | None = None) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if command is None else command
        self.previous_owner: dict[str, Any] | None = None
        self._fd: int | None = None

    def _read(self, fd: int) -> dict[str, Any]:
        try:
            os.lseek(fd, 0, os.SEEK_SET)
            data = json.loads(os.read(fd, 65536).decode("utf-8", errors="replace") or "{}")
        except (OSError, ValueError):
            return {}
        return data if isinstance(data, dict) else {}

    def acquire(self) -> OutputLock:
        """Take the lock.

        :return: self
        :raises OutputInUseError: when another process holds it, naming that process
        :raises OSError: when the folder or its lock file cannot be created (the folder is not writable)
        """
        if self._fd is not None:
            raise RuntimeError(f"{self.path}: this OutputLock is already held")
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            if not _try_lock(fd):
                owner = self._read(fd)
                os.close(fd)
                raise OutputInUseError(
                    f"{self.folder} is in use by another run: {_describe(owner)}; wait for it to end, or use another "
                    f"output folder (the lock is {self.path})"
                )
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            # the owner released (and removed) the file between our open and our lock: lock the new one
            os.close(fd)
        previous = self._read(fd)
        self.previous_owner = previous or None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": self.command,
        }
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(info).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        """Give the lock up and remove its file (a no-op when not held)."""
        if self._fd is None:
            return
        try:
            # removed while still locked, so no process locks a file that is about to disappear
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def stale_note(self) -> str | None:
        """A line about the owner whose lock this one took over (a process that ended without releasing it)."""
        if not self.previous_owner:
            return None
        return f"note: took over the lock of an earlier run that ended without releasing it ({_describe(self.previous_owner)})"

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


__all__ = [
    "LOCK_FILE",
    "PARTIAL_SUFFIX",
    "OutputInUseError",
    "OutputLock",
    "atomic_write_text",
    "partial_path",
    "pid_alive",
    "remove_stale_partials",
]
