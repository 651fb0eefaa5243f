"""A session's log on disk: its path checked, its content's mark, its header read, the newest one found."""

from __future__ import annotations

import datetime
import os
import re
import warnings
from pathlib import Path

from pastel_lite.envs import env_info
from pastel_lite.pastel_config import PastelConfig
from pastel_lite.session_log import config_from_dict, scan_log


def _log_path(log_path: str | os.PathLike) -> Path:
    """`log_path` as a Path, refusing "" and folders with a message saying so."""
    try:
        text = os.fspath(log_path)
    except TypeError:
        raise ValueError(f"log_path must be a file path (str or Path), got {log_path!r}") from None
    if text in ("", b""):
        raise ValueError("log_path is empty; pass a file path such as sessions/my-session.jsonl")
    path = Path(os.fsdecode(text))
    if path.is_dir():
        raise ValueError(f"{path} is a directory; pass a file path inside it, e.g. {path / 'session.jsonl'}")
    return path


def _refuse_a_log(path: Path) -> None:
    """Raise if `path` already holds a log (a new session must not overwrite one)."""
    if path.exists() and path.stat().st_size > 0:
        raise ValueError(
            f"{path} already holds a session log; continue it with "
            f"LabelingSession.resume({str(path)!r}) or choose a new log_path"
        )


def _mark(path: Path) -> tuple[int, int, int]:
    """What identifies the log's current content cheaply: inode, size, modification time."""
    st = os.stat(path)
    return st.st_ino, st.st_size, st.st_mtime_ns


def _config_of(path: Path, header: dict) -> PastelConfig:
    """The header's config, or a `ValueError` naming the field that is wrong."""
    try:
        return config_from_dict(PastelConfig, header["config"])
    except ValueError as exc:
        raise ValueError(
            f"{path} line 1, {exc}; the header was edited or written by another pastel_lite version"
        ) from None


def _created(header: dict) -> float | None:
    """The header's `created` time as a Unix time, or None if absent or unreadable."""
    try:
        return datetime.datetime.strptime(header["created"], "%Y-%m-%dT%H:%M:%S%z").timestamp()
    except (KeyError, TypeError, ValueError):
        return None


def _remove_stale_temps(path: Path) -> None:
    """Remove temp files an interrupted rewrite of this log left (`<log>.tmp`, older random names)."""
    path.with_name(path.name + ".tmp").unlink(missing_ok=True)
    legacy = re.compile(re.escape(path.name) + r"[a-z0-9_]{8}\.tmp")  # tempfile.mkstemp's names
    for stale in path.parent.glob(path.name + "*.tmp"):
        if legacy.fullmatch(stale.name):
            stale.unlink(missing_ok=True)


def latest_log(env_id: str, directory: str | os.PathLike) -> Path | None:
    """The newest unfinished log for `env_id` in `directory` (`*.jsonl`), or None.

    Newest by the header's `created` time, then by modification time. Finished logs (all
    queries answered) and other envs' logs are ignored; a file that cannot be read as a log
    is skipped with a warning naming it. Pass the result to `LabelingSession.resume`.
    """
    env_info(env_id)
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"{directory} is a file, not a directory of session logs")
    best: tuple[tuple[float, float], Path] | None = None
    for path in sorted(directory.glob("*.jsonl")):
        try:
            scan = scan_log(path)
            if scan.header["env_id"] != env_id:
                continue
            if len(scan.records) >= _config_of(path, scan.header).queries(env_id):
                continue
        except (ValueError, OSError) as exc:
            warnings.warn(f"LabelingSession.latest skipped {path}: {exc}", stacklevel=3)
            continue
        mtime = scan.stat.st_mtime
        created = _created(scan.header)
        key = (mtime if created is None else created, mtime)
        if best is None or key > best[0]:
            best = (key, path)
    return None if best is None else best[1]
