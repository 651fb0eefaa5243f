"""The results file `<out>/runs.csv`: one row per run, a header on disk first, whole rows, one writer.

Nothing a sweep computed is lost to a kill: each row is appended whole (one write, then fsync)
after a header that is on disk before it; a rerun moves a torn or malformed line to
`runs.csv.damaged`, keeps every finished row and runs only the missing jobs. One run per results
folder at a time: an advisory lock on `<out>/.runs.lock` (`results_lock`).
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import socket
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

from pastel_lite.atomic_files import write_atomic

COLUMNS = [
    "env",
    "method",
    "regime",
    "theta_index",
    "seed",
    "theta",
    "beta",
    "score",
    "raw_score",
    "clipped",
    "utility",
    "v_min",
    "v_max",
    "f0",
    "f1",
    "f2",
    "f3",
    "queries",
    "seconds",
    "curve",
    "curve_utility",
    "cosine",
    "tree",
]
"""The results CSV's columns; f0..f3 are the chosen tree's scoring features (`FEATURE_NAMES[env]`).

`curve` is the score of the recommendation after each query, `curve_utility` its utility (a JSON
list, exact), so the curve can be rescored with other bounds like the final score; it is empty in
rows written before it was recorded.
"""


KEY_COLUMNS = ("env", "method", "regime", "theta_index", "seed")
"""The columns that identify a run: a results file holds each key once."""

_HEADER = ",".join(COLUMNS)
LOCK_NAME = ".runs.lock"
"""The lock file a run holds in its results folder (`results_lock`)."""


def _scan_results(raw: bytes) -> tuple[list[dict], list[tuple[int, bytes]]]:
    """Split a results file into its rows and its bad lines `(line number, bytes)`.

    A line is bad when it is cut off (no final newline), is not UTF-8, has the wrong number of
    fields, or repeats the header; the first line must be the header (else it is bad too).
    """
    parts = raw.split(b"\n")
    rows: list[dict] = []
    bad: list[tuple[int, bytes]] = []
    for n, part in enumerate(parts[:-1], start=1):
        try:
            fields = next(csv.reader([part.decode("utf-8")]), [])
        except (UnicodeDecodeError, csv.Error):
            fields = []
        if fields == COLUMNS:
            if n != 1:
                bad.append((n, part + b"\n"))
        elif fields and fields[0] == "env" and n == 1:
            raise ValueError(
                f"the results file has the columns {fields}, not {COLUMNS}: it was written by "
                "another version; move it away or pass another --out"
            )
        elif len(fields) == len(COLUMNS) and all(fields[: len(KEY_COLUMNS)]):
            rows.append(dict(zip(COLUMNS, fields)))
        else:
            bad.append((n, part + b"\n"))
    if parts[-1]:
        bad.append((len(parts), parts[-1]))  # cut off: no newline, the write of this row never finished
    if raw and not raw.startswith(_HEADER.encode()):
        bad.insert(0, (0, b""))  # marks "no header"; `repair_results` writes one
    return rows, bad


def read_rows(path: Path) -> list[dict]:
    """Return the rows of a results CSV (empty if it does not exist); bad lines are skipped with a warning.

    Reading never changes the file; a run (`repair_results`) moves bad lines to `<file>.damaged`.
    """
    path = Path(path)
    if not path.exists():
        return []
    rows, bad = _scan_results(path.read_bytes())
    lines = [n for n, _ in bad if n]
    if lines:
        warnings.warn(
            f"{path}: skipped {len(lines)} torn or malformed line(s) (line {_numbers(lines)}); "
            "the next run moves them to a .damaged file and redoes their runs",
            stacklevel=2,
        )
    return rows


def _numbers(lines: list[int]) -> str:
    return ", ".join(map(str, lines[:10])) + (", ..." if len(lines) > 10 else "")


def repair_results(path: Path) -> list[dict]:
    """Make `path` a well-formed results CSV and return its rows.

    Writes the header (flushed and fsynced) if the file is missing or empty; moves every bad line
    (see `_scan_results`: a row cut off by a kill, a header in the middle) to `<path>.damaged`
    with a warning, appending there, never deleting. Call it only while holding `results_lock`.
    """
    path = Path(path)
    for stray in path.parent.glob(".*.tmp"):  # a `write_atomic` killed before its rename; we hold the lock
        stray.unlink(missing_ok=True)
    raw = path.read_bytes() if path.exists() else b""
    rows, bad = _scan_results(raw)
    if raw and not bad:
        return rows
    moved = [(n, line) for n, line in bad if n]
    if moved:
        damaged = path.with_name(path.name + ".damaged")
        with damaged.open("ab") as handle:
            handle.write(b"".join(line if line.endswith(b"\n") else line + b"\n" for _, line in moved))
            handle.flush()
            os.fsync(handle.fileno())
        lines = _numbers([n for n, _ in moved])
        warnings.warn(
            f"{path}: moved {len(moved)} torn or malformed line(s) (line {lines}) to {damaged}; "
            "their runs will be redone",
            stacklevel=2,
        )
    write_rows(path, rows)
    return rows


def write_rows(path: Path, rows: Sequence[dict]) -> None:
    """Replace the results CSV `path` by the header and `rows`, atomically (`write_atomic`)."""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, text.getvalue())


def _row_bytes(row: dict) -> bytes:
    text = io.StringIO()
    csv.DictWriter(text, fieldnames=COLUMNS).writerow(row)
    return text.getvalue().encode("utf-8")


def append_row(fd: int, row: dict) -> None:
    """Append one CSV row to the open file `fd` whole: one write, then fsync.

    A failed write (a full disk) is cut back to where the row began, and the `OSError` says the
    row was not saved.
    """
    data, start = _row_bytes(row), os.lseek(fd, 0, os.SEEK_END)
    try:
        view = memoryview(data)
        while view:  # one write unless the system writes part of it (then the rest; a kill there tears it)
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, start)
        raise OSError(
            e.errno,
            f"the row of {row.get('method')} on {row.get('env')} was not saved "
            f"({e.strerror}); rerun the command to redo it",
        ) from e


def _lock(fd: int) -> None:
    """Take an exclusive advisory lock on `fd` without waiting (`OSError` if another process holds it)."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


class ResultsLocked(RuntimeError):
    """Another run holds the results folder's lock."""


_HELD: set[str] = set()
"""The lock files this process holds (resolved paths)."""


@contextlib.contextmanager
def results_lock(out: Path) -> Iterator[Path]:
    """Hold the lock of results folder `out` (`<out>/.runs.lock`) for one run; yield the lock file.

    Raises `ResultsLocked` naming the holder (pid, host, start, command) when another run has it.
    The system drops the lock when the holder ends, even by kill -9, so it never goes stale.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    key = str(path.resolve())
    if key in _HELD:  # this process holds it already (`main` around `run_all`): re-entrant
        yield path
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            _lock(fd)
        except OSError:
            holder = path.read_text(errors="replace").strip() or "a process that has not written its name yet"
            raise ResultsLocked(
                f"{out} is in use by another run ({holder}); wait for it to finish, or pass another --out"
            ) from None
        command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv and sys.argv[0] else "python"
        os.ftruncate(fd, 0)
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}, started {started}: {command}\n".encode())
        _HELD.add(key)
        try:
            yield path
        finally:
            _HELD.discard(key)
    finally:
        os.close(fd)  # releases the lock
