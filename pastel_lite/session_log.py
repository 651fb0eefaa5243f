"""The labelling-session log: JSON Lines, one header line and one line per answer.

The header carries the schema, env, seed, config, library version and creation time; each answer
line carries both trees as JSON in display order, which of them is `a`, the choice and the time.

Writing: an answer is appended whole and forced to disk, or not at all (a failed write is cut
back to the last complete line); an undo or a repair rewrites the file atomically (temp file,
fsync, rename). One writer per log: a session holds `LogLock` on `<log>.lock` for its life.
Reading: `scan_log` checks every field of every line and says where the damage is; a cut-off
last line, or with `upto="last_good"` everything from the first damaged line on, is returned
apart so the caller can keep it in `<log>.damaged` (a person's lines are never deleted).

This module reads a log; what a line holds is in `log_format`, the field checks in `log_checks`,
writing in `log_writes` and the lock in `log_lock`. Their public names are re-exported here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from pastel_lite.log_checks import (  # noqa: F401  (re-exported: the log's public names live here)
    ADDED_FIELDS,
    _answer_problem,
    _header_problem,
    _loads,
    _start_of,
    config_from_dict,
)
from pastel_lite.log_format import (  # noqa: F401
    CHOICES,
    MAX_SEED,
    SCHEMA,
    SCHEMA_VERSION,
    UPTO,
    Answer,
    answer_o,
    check_seed,
    library_version,
    new_header,
)
from pastel_lite.log_lock import LogLock  # noqa: F401
from pastel_lite.log_writes import append_damaged, append_record, rewrite_log, write_atomic  # noqa: F401


@dataclass
class LogScan:
    """A checked log: the kept lines (header first) and the bytes set apart from `cut` on."""

    header: dict
    records: list[dict]
    """The answer records, in order."""
    lines: list[int]
    """1-based line number of the header and of each record."""
    starts: list[int]
    ends: list[int]
    """Byte offsets where the header and each record start, and just past their newline."""
    data: bytes
    """The whole file as read."""
    cut: int
    """Offset from which the file is not kept (`len(data)` when all of it is)."""
    problem: str
    """Why `data[cut:]` is not kept: "line 7 is cut off ..." ("" when all of it is)."""
    stat: os.stat_result
    """The file's stat when it was read."""

    @property
    def dropped(self) -> bytes:
        """The bytes set apart, verbatim."""
        return self.data[self.cut :]


def damage_hint(path: Path, kept: int, line: int) -> str:
    """The sentence that tells how to resume a log damaged at `line` after `kept` good answers."""
    return (
        f"the log was edited or damaged; LabelingSession.resume({str(path)!r}, upto='last_good') "
        f"resumes the {kept} answer(s) before it and moves line {line} onward to {path.name}.damaged"
    )


def scan_log(path: str | os.PathLike, upto: str | None = None) -> LogScan:
    """Read and check every line of a session log (see `UPTO` for `upto`).

    Blank lines are ignored; a complete last record without its newline is kept. A last line that
    is not valid JSON and has no newline (cut off mid-write) is set apart; with `upto="last_good"`,
    so is everything from the first line with a wrong field. Any other damage raises a
    `ValueError` naming the line and the field.
    """
    if upto not in UPTO:
        raise ValueError(f"upto must be one of {UPTO}, got {upto!r}")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no session log at {path}; start one with LabelingSession(env_id, {str(path)!r})")
    with open(path, "rb") as fh:
        stat = os.fstat(fh.fileno())
        data = fh.read()
    scan = LogScan({}, [], [], [], [], data, len(data), "", stat)
    start, n = 0, 0
    while start < len(data):
        stop = data.find(b"\n", start)
        end = len(data) if stop < 0 else stop + 1
        raw, n = data[start:end], n + 1
        if raw.strip():
            problem, cut_off = _scan_line(scan, raw, n, last=stop < 0)
            if problem and not scan.lines:
                raise ValueError(f"{path} {problem}; it is not an intact pastel_lite session log")
            if problem:
                scan.cut, scan.problem = start, problem
                if upto is None and not cut_off:
                    raise ValueError(f"{path} {problem}; {damage_hint(path, len(scan.records), n)}")
                break
            scan.lines.append(n)
            scan.starts.append(start)
            scan.ends.append(end)
        start = end
    if not scan.lines:
        raise ValueError(f"{path} has no complete header line; it is not a pastel_lite session log")
    return scan


def _scan_line(scan: LogScan, raw: bytes, n: int, last: bool) -> tuple[str, bool]:
    """Add line `n` to `scan` if it checks out; else say what is wrong, and if it is cut off."""
    try:
        value = _loads(raw)
    except ValueError as exc:
        if last and scan.lines:
            return f"line {n} is cut off: no newline and not valid JSON ({exc}; {_start_of(raw)})", True
        return f"line {n} is not valid JSON ({exc}; {_start_of(raw)})", False
    if not scan.lines:
        problem = _header_problem(value)
        if not problem:
            scan.header = value
        return problem or "", False
    problem = _answer_problem(value, len(scan.records) + 1, scan.header["env_id"])
    if problem:
        return f"line {n}, {problem}", False
    scan.records.append(value)
    return "", False


def read_log(path: str | os.PathLike, upto: str | None = None) -> tuple[dict, list[dict], str]:
    """Return `(header, answer records, dropped text)` of a session log (`scan_log`).

    `dropped` is a cut-off last line (or, with `upto="last_good"`, everything from the first
    damaged line on) as text; the file is not changed. Any other damage raises `ValueError`.
    """
    scan = scan_log(path, upto)
    return scan.header, scan.records, scan.dropped.decode("utf-8", errors="replace")
