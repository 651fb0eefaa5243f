"""The labelling-session log: JSON Lines, one header line and one line per answer.

The header carries the schema, env, seed, config, library version and creation time; each answer
line carries both trees as JSON in display order, which of them is `a`, the choice and the time.

Writing: an answer is appended whole and forced to disk, or not at all (a failed write is cut
back to the last complete line); an undo or a repair rewrites the file atomically (temp file,
fsync, rename). One writer per log: a session holds `LogLock` on `<log>.lock` for its life.
Reading: `scan_log` checks every field of every line and says where the damage is; a cut-off
last line, or with `upto="last_good"` everything from the first damaged line on, is returned
apart so the caller can keep it in `<log>.damaged` (a person's lines are never deleted).
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import numbers
import os
import socket
import time
import types
import typing
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from pastel_lite.envs import ENV_IDS
from pastel_lite.trees import Tree
from pastel_lite.tree_formats import from_json, to_json

SCHEMA = "pastel-lite/labeling-session"
SCHEMA_VERSION = 1
CHOICES = ("left", "right", "same")
"""What a person can answer: the left tree is better, the right one is, or about the same."""
UPTO = (None, "last_good")
"""How far `scan_log`/`LabelingSession.resume` read a damaged log: None refuses it (only a
cut-off last line is set apart); "last_good" keeps the answers before the first damaged line."""
MAX_SEED = 2**63 - 1
_MAX_NESTING = 100  # a tree of the deepest allowed depth nests about 2 * depth + 3 levels
_MAX_DIGITS = 40  # longer integers are no seed, index or threshold a session writes
_BINARY = getattr(os, "O_BINARY", 0)  # no newline translation on Windows


def library_version() -> str:
    """Return the installed pastel-lite version ("unknown" when run from a bare checkout)."""
    try:
        return metadata.version("pastel-lite")
    except metadata.PackageNotFoundError:
        return "unknown"


def check_seed(seed: typing.Any) -> int:
    """Return `seed` as an int, or raise `ValueError` unless it is an integer in [0, 2**63)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be an integer from 0 to 2**63 - 1, got {seed!r}; "
                         "pass a non-negative whole number such as seed=0")
    return int(seed)


def new_header(env_id: str, seed: int, config: typing.Any) -> dict:
    """Return the header line of a new log for `env_id`, `seed` and a config dataclass."""
    return {"schema": SCHEMA, "version": SCHEMA_VERSION, "env_id": env_id, "seed": check_seed(seed),
            "config": dataclasses.asdict(config), "library_version": library_version(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


@dataclass(frozen=True)
class Answer:
    """One logged answer: the pair `(i, k)` = (a, b) as candidate indices, shown `left`/`right`."""

    t: int
    """1-based number of this answer."""
    pair: tuple[int, int]
    left: Tree
    right: Tree
    left_is_a: bool
    choice: str
    """"left", "right" or "same"."""
    time: float
    """Unix time of the answer."""

    @property
    def o(self) -> float:
        """The answer relative to (a, b): 1 = a preferred, 0 = b preferred, 0.5 = about the same."""
        return answer_o(self.choice, self.left_is_a)

    def to_record(self, env_id: str) -> dict:
        """Return the JSON-ready log line of this answer."""
        return {"type": "answer", "t": self.t, "pair": list(self.pair),
                "left": json.loads(to_json(self.left, env_id=env_id)),
                "right": json.loads(to_json(self.right, env_id=env_id)),
                "left_is": "a" if self.left_is_a else "b", "choice": self.choice, "o": self.o,
                "time": self.time}

    @classmethod
    def from_record(cls, record: dict) -> "Answer":
        """Parse a log line written by `to_record` (`scan_log` has checked its fields)."""
        return cls(int(record["t"]), (int(record["pair"][0]), int(record["pair"][1])),
                   from_json(json.dumps(record["left"])), from_json(json.dumps(record["right"])),
                   record["left_is"] == "a", str(record["choice"]), float(record["time"]))


def answer_o(choice: str, left_is_a: bool) -> float:
    """`o` of `choice` about a pair shown with `a` on the left (`left_is_a`) or on the right."""
    return 0.5 if choice == "same" else float((choice == "left") == left_is_a)


# --- reading and checking ------------------------------------------------------------------------


def _unique_keys(pairs: list[tuple[str, typing.Any]]) -> dict:
    record = {}
    for key, value in pairs:
        if key in record:
            raise ValueError(f"duplicate key {key!r}")
        record[key] = value
    return record


def _no_constant(name: str) -> typing.NoReturn:
    raise ValueError(f"{name} is not a number JSON allows")


def _int(text: str) -> int:
    if len(text.lstrip("-")) > _MAX_DIGITS:
        raise ValueError(f"an integer with {len(text.lstrip('-'))} digits")
    return int(text)


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:30]} is out of range")
    return value


def _loads(raw: bytes) -> typing.Any:
    """One JSON value, refusing duplicate keys, NaN/Infinity, huge numbers and deep nesting."""
    try:
        value = json.loads(raw.decode("utf-8"), object_pairs_hook=_unique_keys, parse_int=_int,
                           parse_float=_float, parse_constant=_no_constant)
    except RecursionError:
        raise ValueError(f"values nested more than {_MAX_NESTING} levels deep") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{exc.msg} (column {exc.colno})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"the bytes are not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    stack = [(value, 1)]
    while stack:
        item, level = stack.pop()
        if level > _MAX_NESTING:
            raise ValueError(f"values nested more than {_MAX_NESTING} levels deep")
        if isinstance(item, dict):
            stack.extend((v, level + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, level + 1) for v in item)
    return value


def _short(value: typing.Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _start_of(raw: bytes) -> str:
    """The start of a raw line, for an error message."""
    return f"it starts {raw[:40].decode('utf-8', errors='replace')!r}"


def _is_int(value: typing.Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: typing.Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _header_problem(header: typing.Any) -> str | None:
    """Why `header` is not a session header ("line 1, field 'seed': expected ..."), or None."""
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        return f"is not a pastel_lite session log: its first line should carry schema {SCHEMA!r}"
    version = header.get("version")
    if not _is_int(version) or version < 1:
        return f"line 1, field 'version': expected a positive integer, got {_short(version)}"
    if version > SCHEMA_VERSION:
        return (f"uses session-log schema version {version}, but this pastel_lite "
                f"({library_version()}) reads up to {SCHEMA_VERSION}; upgrade pastel_lite to resume it")
    if header.get("env_id") not in ENV_IDS:
        return f"line 1, field 'env_id': expected one of {list(ENV_IDS)}, got {_short(header.get('env_id'))}"
    seed = header.get("seed")
    if not _is_int(seed) or not 0 <= seed <= MAX_SEED:
        return f"line 1, field 'seed': expected an integer from 0 to 2**63 - 1, got {_short(seed)}"
    if not isinstance(header.get("config"), dict):
        return ("line 1, field 'config': expected an object of config fields, got "
                f"{_short(header.get('config'))}")
    for key in ("library_version", "created"):
        if key in header and not isinstance(header[key], str):
            return f"line 1, field {key!r}: expected a string, got {_short(header[key])}"
    return None


_TREE_ERRORS = (ValueError, TypeError, KeyError, AttributeError, IndexError, RecursionError, OverflowError)
"""What a tree reader may raise on a hand-edited tree; caught so the message names the log line."""


def _answer_problem(record: typing.Any, t: int, env_id: str) -> str | None:
    """Why `record` is not answer `t` of a log for `env_id` ("field 'o': expected ..."), or None."""
    if not isinstance(record, dict):
        return f"expected an answer record (a JSON object), got {_short(record)}"
    if record.get("type") != "answer":
        return f"field 'type': expected 'answer', got {_short(record.get('type'))}"
    missing = [k for k in ("t", "pair", "left", "right", "left_is", "choice", "o", "time") if k not in record]
    if missing:
        return (f"field {missing[0]!r}: missing (an answer record has t, pair, left, right, left_is, "
                "choice, o, time)")
    if not _is_int(record["t"]) or record["t"] != t:
        return (f"field 't': expected {t} (answers are numbered 1, 2, 3, ... in order), "
                f"got {_short(record['t'])}")
    pair = record["pair"]
    if not (isinstance(pair, list) and len(pair) == 2 and all(_is_int(i) and i >= 0 for i in pair)
            and pair[0] != pair[1]):
        return f"field 'pair': expected two different candidate indices >= 0, got {_short(pair)}"
    for side in ("left", "right"):
        try:
            from_json(json.dumps(record[side]), env_id=env_id)
        except _TREE_ERRORS as exc:
            return f"field {side!r}: expected a {env_id} tree document, but {exc}"
    if record["left_is"] not in ("a", "b"):
        return f"field 'left_is': expected 'a' or 'b', got {_short(record['left_is'])}"
    if record["choice"] not in CHOICES:
        return f"field 'choice': expected one of {CHOICES}, got {_short(record['choice'])}"
    o = answer_o(record["choice"], record["left_is"] == "a")
    if not _is_number(record["o"]) or record["o"] != o:
        return (f"field 'o': expected {o} (choice {record['choice']!r} with left_is "
                f"{record['left_is']!r}), got {_short(record['o'])}")
    if not _is_number(record["time"]):
        return f"field 'time': expected a finite number (Unix time), got {_short(record['time'])}"
    return None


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
        return self.data[self.cut:]


def damage_hint(path: Path, kept: int, line: int) -> str:
    """The sentence that tells how to resume a log damaged at `line` after `kept` good answers."""
    return (f"the log was edited or damaged; LabelingSession.resume({str(path)!r}, upto='last_good') "
            f"resumes the {kept} answer(s) before it and moves line {line} onward to {path.name}.damaged")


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


# --- writing -------------------------------------------------------------------------------------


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
            raise OSError(exc.errno, f"the answer was NOT saved: writing to {path} failed "
                                     f"({exc.strerror or exc}); {_cut_back(fd, size)}") from exc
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
        raise ValueError(f"{path} ends in a cut-off line, so nothing was appended; resume the log "
                         f"(LabelingSession.resume({str(path)!r})), which moves that line to "
                         f"{path.name}.damaged") from None
    return b"\n"


def _cut_back(fd: int, size: int) -> str:
    """Truncate to `size` (the last complete line) and say how that went, for the error message."""
    try:
        os.ftruncate(fd, size)
        os.fsync(fd)
    except OSError as exc:
        return (f"cutting the log back also failed ({exc.strerror or exc}), so it may end in a fragment: "
                "free some space, then resume the log, which moves the fragment to <log>.damaged")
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


# --- one writer per log --------------------------------------------------------------------------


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
                raise ValueError(f"{self.log_path} is in use by another labelling session "
                                 f"({self.holder()}); only one session may write a log at a time. "
                                 "Close that one (session.close(), or stop its kernel) and resume "
                                 "again, or resume a copy of the log") from None
            if os.name == "nt" or _same_file(fd, self.path):
                break
            os.close(fd)  # the holder removed the file as we opened it: lock the new one
        self._fd: int | None = fd
        self.info = {"pid": os.getpid(), "host": socket.gethostname(),
                     "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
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


# --- the header's config -------------------------------------------------------------------------


ADDED_FIELDS: dict[str, dict[str, typing.Any]] = {
    "PastelConfig": {"estimator": "sgd", "prior_scale": 3.0, "nonnegative": False, "recommendation": "vote",
                     "distinct": False},
    "AdaptiveConfig": {"first": None},
}
"""Config fields added after logs of schema version 1 were first written, with the value that
reproduces such a log (the behaviour before the field existed), by config class name."""


def config_from_dict(cls: type, data: typing.Any, where: str = "config") -> typing.Any:
    """Rebuild a (nested) frozen config dataclass from `dataclasses.asdict` output.

    A field the log predates (`ADDED_FIELDS`) takes the value that reproduces the log, not the
    current default, so an older session replays exactly. A value of the wrong type raises a
    `ValueError` naming the field (`where` names the root, e.g. "config.evolve.population").
    """
    if not isinstance(data, dict):
        raise ValueError(f"field {where!r}: expected an object of {cls.__name__} fields, got {_short(data)}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"field {where!r}: {cls.__name__} has no field(s) {sorted(unknown)}; the log "
                         "was written by a different pastel_lite version")
    kwargs = {k: v for k, v in ADDED_FIELDS.get(cls.__name__, {}).items() if k in names and k not in data}
    for name, value in data.items():
        kwargs[name] = _config_value(hints[name], value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"field {where!r}: {exc}") from None


def _config_value(hint: typing.Any, value: typing.Any, where: str) -> typing.Any:
    """`value` as the config field of type `hint` wants it (lists become tuples), or `ValueError`."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _config_value(inner[0], value, where) if len(inner) == 1 else value
    if dataclasses.is_dataclass(hint):
        return config_from_dict(hint, value, where)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list):
            raise ValueError(f"field {where!r}: expected a list, got {_short(value)}")
        items = [args[0]] * len(value) if args[-1:] == (Ellipsis,) else list(args)
        if len(value) != len(items):
            raise ValueError(f"field {where!r}: expected a list of {len(items)} values, got {_short(value)}")
        return tuple(_config_value(h, v, f"{where}[{i}]") for i, (h, v) in enumerate(zip(items, value)))
    checks = {int: (_is_int, "an integer"), float: (_is_number, "a finite number"),
              bool: (lambda v: isinstance(v, bool), "true or false"),
              str: (lambda v: isinstance(v, str), "a string")}
    if hint in checks and not checks[hint][0](value):
        raise ValueError(f"field {where!r}: expected {checks[hint][1]}, got {_short(value)}")
    return value
