"""Writing a session log: append one answer whole and fsynced or not at all; rewrite atomically.

A failed append is cut back to the last complete line; an undo or a repair rewrites the file
through a temp file, fsync and rename; lines set apart on reading go to `<log>.damaged`.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

from pastel_lite.log_checks import _loads

_BINARY = getattr(os, "O_BINARY", 0)  # no newline translation on Windows


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        if written <= 0:
            raise OSError(errno.EIO, "the write made no progress")
        view = view[written:]


def append_record(path: str | os.PathLike, record: dict) -> int:
    """Append one JSON line and force it to disk, or raise `OSError` with the file unchanged.

    A complete last line that lacks its newline gets one first; a cut-off last line raises
    `ValueError` (resuming the log sets it apart). Returns the file's new size in bytes.
    """
    path = Path(path)
    line = (json.dumps(record, allow_nan=False) + "\n").encode("utf-8")
    fd = os.open(path, os.O_RDWR | os.O_APPEND | _BINARY)
    try:
        size = os.fstat(fd).st_size
        if size and _read_at(fd, size - 1, 1) != b"\n":
            line = _repair_tail(fd, size, path) + line
        try:
            _write_all(fd, line)
            os.fsync(fd)
        except OSError as exc:
            raise OSError(
                exc.errno,
                f"the answer was NOT saved: writing to {path} failed "
                f"({exc.strerror or exc}); {_cut_back(fd, size)}",
            ) from exc
        return size + len(line)
    finally:
        os.close(fd)


def _read_at(fd: int, offset: int, n: int) -> bytes:
    os.lseek(fd, offset, os.SEEK_SET)
    return os.read(fd, n)


def _repair_tail(fd: int, size: int, path: Path) -> bytes:
    """b"\\n" if the newline-less last line is a complete JSON value; else raise `ValueError`."""
    end = start = size
    while end > 0:  # the last line starts after the last newline, read back 64 KB at a time
        begin = max(0, end - 65536)
        at = _read_at(fd, begin, end - begin).rfind(b"\n")
        start = begin + at + 1 if at >= 0 else begin
        if at >= 0:
            break
        end = begin
    try:
        _loads(_read_at(fd, start, size - start))
    except ValueError:
        raise ValueError(
            f"{path} ends in a cut-off line, so nothing was appended; resume the log "
            f"(LabelingSession.resume({str(path)!r})), which moves that line to "
            f"{path.name}.damaged"
        ) from None
    return b"\n"


def _cut_back(fd: int, size: int) -> str:
    """Truncate to `size` (the last complete line) and say how that went, for the error message."""
    try:
        os.ftruncate(fd, size)
        os.fsync(fd)
    except OSError as exc:
        return (
            f"cutting the log back also failed ({exc.strerror or exc}), so it may end in a fragment: "
            "free some space, then resume the log, which moves the fragment to <log>.damaged"
        )
    return "the log is unchanged; free some disk space and answer again"


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Replace `path` by `data` atomically: write `<path>.tmp`, fsync, rename over, fsync the folder.

    The temp name is fixed, so an interrupted write leaves at most that one file, which the next
    write replaces (`LabelingSession.resume` also removes it).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | _BINARY, 0o644)
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if os.name != "nt":  # Windows cannot open a folder to fsync it
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def rewrite_log(path: str | os.PathLike, records: list[dict]) -> None:
    """Replace the file by `records`, one JSON line each, atomically (`write_atomic`)."""
    write_atomic(path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in records).encode("utf-8"))


def append_damaged(path: Path, data: bytes) -> Path:
    """Append `data` (lines set apart from the log `path`) to `<log>.damaged`, fsynced; return it."""
    damaged = path.with_name(path.name + ".damaged")
    with open(damaged, "ab") as fh:
        if fh.tell() and not data.startswith(b"\n"):
            fh.write(b"\n")  # keep an earlier, newline-less tail on its own line
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return damaged
