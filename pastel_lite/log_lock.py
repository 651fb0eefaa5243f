"""One writer per log: `LogLock`, an advisory lock on `<log>.lock` that names its holder."""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

from pastel_lite.log_writes import _BINARY, _write_all


def _try_lock(fd: int) -> None:
    """Take the lock on `fd` without waiting; `OSError` if another holder has it."""
    if os.name == "nt":
        import msvcrt

        os.lseek(fd, 1 << 30, os.SEEK_SET)  # a byte far past the holder info, which stays readable
        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    else:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


class LogLock:
    """An advisory lock on `<log>.lock`, held until `release()`; the file says who holds it.

    Another holder (in this or another process) makes the constructor raise a `ValueError` naming
    it (pid, host, since when). The operating system drops the lock when the process dies.
    """

    def __init__(self, log_path: str | os.PathLike) -> None:
        self.log_path = Path(log_path)
        self.path = self.log_path.with_name(self.log_path.name + ".lock")
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | _BINARY, 0o644)
            try:
                _try_lock(fd)
            except OSError:
                os.close(fd)
                raise ValueError(
                    f"{self.log_path} is in use by another labelling session "
                    f"({self.holder()}); only one session may write a log at a time. "
                    "Close that one (session.close(), or stop its kernel) and resume "
                    "again, or resume a copy of the log"
                ) from None
            if os.name == "nt" or _same_file(fd, self.path):
                break
            os.close(fd)  # the holder removed the file as we opened it: lock the new one
        self._fd: int | None = fd
        self.info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.lseek(fd, 0, os.SEEK_SET)
        os.ftruncate(fd, 0)
        _write_all(fd, (json.dumps(self.info) + "\n").encode("utf-8"))

    @property
    def held(self) -> bool:
        """True until `release()`."""
        return self._fd is not None

    def holder(self) -> str:
        """Who holds the lock, from the lock file: "pid 123 on host 'box' since 2026-...T12:00:00"."""
        try:
            info = json.loads(self.path.read_text(encoding="utf-8"))
            return f"pid {info['pid']} on host {info['host']!r} since {info['since']}"
        except (OSError, ValueError, KeyError, TypeError):
            return "a session that has not written its name yet"

    def release(self) -> None:
        """Drop the lock and remove the lock file (idempotent)."""
        if self._fd is None:
            return
        if os.name != "nt":
            self.path.unlink(missing_ok=True)  # while still held, so no one locks a removed file
        os.close(self._fd)
        self._fd = None

    def __repr__(self) -> str:
        return f"LogLock({str(self.log_path)!r}, {'held' if self.held else 'released'})"


def _same_file(fd: int, path: Path) -> bool:
    try:
        return os.fstat(fd).st_ino == os.stat(path).st_ino
    except FileNotFoundError:
        return False
