"""Replacing a results or cache file atomically: a kill or a full disk leaves the old file or the new one.

Used for the experiments' tables, figures, `runs.csv` repairs and the JSON caches; a session log
has its own writer (`log_writes.write_atomic`, a fixed temp name the session cleans up).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read the process's umask (the only way is to set it), then put it back


def write_atomic(path: Path, data: str | bytes) -> None:
    """Replace `path` by `data` atomically: a temporary file beside it, fsync, `os.replace`, fsync the folder.

    A kill or a full disk leaves the old file or the new one, never a torn or empty one. The
    temporary file is `.<name>.*.tmp`; one left by a kill is removed by `runs_file.repair_results`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_UMASK
        os.chmod(tmp, mode)  # mkstemp makes 0600; keep the mode a plain write would give
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode("utf-8") if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if hasattr(os, "O_DIRECTORY"):  # make the rename itself durable (POSIX)
        folder = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)
