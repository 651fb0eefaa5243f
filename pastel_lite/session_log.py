"""The labelling-session log: JSON Lines, one header line and one line per answer.

The header carries the schema, env, seed, config, library version and creation time; each answer
line carries both trees as JSON in display order, which of them is `a`, the choice and the time.
Answers are appended with flush + fsync; an undo rewrites the file atomically (temp file, fsync,
rename). `read_log` drops a cut-off last line and refuses foreign, newer or damaged logs.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import time
import typing
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from pastel_lite.trees import Tree
from pastel_lite.tree_formats import from_json, to_json

SCHEMA = "pastel-lite/labeling-session"
SCHEMA_VERSION = 1
CHOICES = ("left", "right", "same")
"""What a person can answer: the left tree is better, the right one is, or about the same."""


def library_version() -> str:
    """Return the installed pastel-lite version ("unknown" when run from a bare checkout)."""
    try:
        return metadata.version("pastel-lite")
    except metadata.PackageNotFoundError:
        return "unknown"


def new_header(env_id: str, seed: int, config: typing.Any) -> dict:
    """Return the header line of a new log for `env_id`, `seed` and a config dataclass."""
    return {"schema": SCHEMA, "version": SCHEMA_VERSION, "env_id": env_id, "seed": int(seed),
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
        if self.choice == "same":
            return 0.5
        return float((self.choice == "left") == self.left_is_a)

    def to_record(self, env_id: str) -> dict:
        """Return the JSON-ready log line of this answer."""
        return {"type": "answer", "t": self.t, "pair": list(self.pair),
                "left": json.loads(to_json(self.left, env_id=env_id)),
                "right": json.loads(to_json(self.right, env_id=env_id)),
                "left_is": "a" if self.left_is_a else "b", "choice": self.choice, "o": self.o,
                "time": self.time}

    @classmethod
    def from_record(cls, record: dict) -> "Answer":
        """Parse a log line written by `to_record`."""
        return cls(int(record["t"]), (int(record["pair"][0]), int(record["pair"][1])),
                   from_json(json.dumps(record["left"])), from_json(json.dumps(record["right"])),
                   record["left_is"] == "a", str(record["choice"]), float(record["time"]))


def append_record(path: Path, record: dict) -> None:
    """Append one JSON line and force it to disk before returning."""
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def rewrite_log(path: Path, records: list[dict]) -> None:
    """Replace the file by `records` atomically: write a temp file, fsync, rename over."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.writelines(json.dumps(r) + "\n" for r in records)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_log(path: str | os.PathLike) -> tuple[dict, list[dict], str]:
    """Return `(header, answer records, dropped text)` of a session log.

    A last line without its newline (cut off mid-write) is dropped and returned as text; any other
    damage raises `ValueError`.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no session log at {path}; start one with LabelingSession(env_id, {str(path)!r})")
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    dropped = lines.pop()  # "" when the file ends with a newline, as complete logs do
    records = []
    for n, line in enumerate(lines, start=1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            raise ValueError(f"{path} line {n} is not valid JSON ({line[:60]!r}); "
                             "this is not an intact pastel_lite session log") from None
    if not records:
        raise ValueError(f"{path} has no complete header line; it is not a pastel_lite session log")
    header = records[0]
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        raise ValueError(f"{path} is not a pastel_lite session log: its first line should carry "
                         f"schema {SCHEMA!r}")
    if not isinstance(header.get("version"), int) or header["version"] > SCHEMA_VERSION:
        raise ValueError(f"{path} uses session-log schema version {header.get('version')!r}, but "
                         f"this pastel_lite ({library_version()}) reads up to {SCHEMA_VERSION}; "
                         "upgrade pastel_lite to resume it")
    for n, record in enumerate(records[1:], start=2):
        if not isinstance(record, dict) or record.get("type") != "answer":
            raise ValueError(f"{path} line {n} is not an answer record")
    return header, records[1:], dropped


ADDED_FIELDS: dict[str, dict[str, typing.Any]] = {
    "PastelConfig": {"estimator": "sgd", "prior_scale": 3.0, "nonnegative": False, "recommendation": "vote"},
    "AdaptiveConfig": {"first": None},
}
"""Config fields added after logs of schema version 1 were first written, with the value that
reproduces such a log (the behaviour before the field existed), by config class name."""


def config_from_dict(cls: type, data: dict) -> typing.Any:
    """Rebuild a (nested) frozen config dataclass from `dataclasses.asdict` output.

    A field the log predates (`ADDED_FIELDS`) takes the value that reproduces the log, not the
    current default, so an older session replays exactly.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {sorted(unknown)}; the log was written "
                         "by a different pastel_lite version")
    kwargs = {k: v for k, v in ADDED_FIELDS.get(cls.__name__, {}).items() if k not in data}
    for name, value in data.items():
        inner = [t for t in typing.get_args(hints[name]) or (hints[name],) if dataclasses.is_dataclass(t)]
        if isinstance(value, dict) and inner:
            value = config_from_dict(inner[0], value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)
