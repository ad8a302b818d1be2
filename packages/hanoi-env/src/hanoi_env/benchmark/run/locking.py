"""One writer per results file: an advisory lock beside it.

``ResultsLock(path)`` takes ``fcntl.flock`` on ``PATH.lock`` without waiting and writes the
holder's pid into it; a second writer of the same file gets :class:`ResultsLockedError` at
once, naming that pid. The lock is the kernel's: it goes with the process (a killed run
leaves no stale lock, only the file, which the next writer takes over). The lock file is
removed on release; a writer that took the lock on a file another one removed meanwhile
notices (another inode at the path) and takes it again, so two writers never both hold it.
``flock`` is Unix only, like the rest of the harness's process handling.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from hanoi_env.benchmark.errors import BenchmarkError

__all__ = ["ResultsLock", "ResultsLockedError", "lock_holder", "lock_path"]


class ResultsLockedError(BenchmarkError):
    """Another process is writing this results file."""

    @classmethod
    def of(cls, path: Path | str, pid: str) -> ResultsLockedError:
        return cls(f"results file {path} is being written by process {pid} (lock {lock_path(path)}); "
                   "wait for that run to end, or write to another --out or --label")


def lock_path(path: Path | str) -> Path:
    """The lock file of results file ``path``."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def _pid_in(lock: Path) -> str:
    try:
        return lock.read_text().strip() or "unknown"
    except OSError:
        return "unknown"


class ResultsLock:
    """The exclusive lock of one results file, held from :meth:`acquire` to :meth:`release`."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.lock = lock_path(self.path)
        self._fd: int | None = None

    def acquire(self) -> ResultsLock:
        """Take the lock, or raise :class:`ResultsLockedError` naming the holder's pid."""
        self.lock.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.lock, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as err:
                os.close(fd)
                if err.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise ResultsLockedError.of(self.path, _pid_in(self.lock)) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder before us removed this file as we opened it: take the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and let go (a no-op when not held)."""
        if self._fd is None:
            return
        try:
            self.lock.unlink(missing_ok=True)
        finally:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_holder(path: Path | str) -> str | None:
    """The pid (as recorded) of the process writing results file ``path``, or None."""
    probe = ResultsLock(path)
    if not probe.lock.exists():
        return None
    try:
        fd = os.open(probe.lock, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return _pid_in(probe.lock)
    finally:
        os.close(fd)
    return None
