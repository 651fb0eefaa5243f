"""A disk that fills up, for tests of writers that must never leave a fragment."""

from __future__ import annotations

import errno
import os


class FailingDisk:
    """Stands in for `os.write`: the first `room` bytes reach the file, then ENOSPC."""

    def __init__(self, room: int) -> None:
        self.room, self.real = room, os.write

    def __call__(self, fd: int, data: bytes) -> int:
        if self.room <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        written = self.real(fd, bytes(data[: self.room]))
        self.room -= written
        return written
