"""A headless labelling session: a person answers tree-vs-tree queries, every answer is logged.

The log is JSON Lines: one header line (schema, env, seed, config, library version, time) and one
line per answer (both trees as JSON in display order, which of them is `a`, the choice, the time),
each appended with flush + fsync before the session moves on. `LabelingSession.resume` replays
the log through the same `propose`/`step` loop and checks that every logged pair is the pair the
replay proposes, so a resumed session is exactly the session that wrote the log.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import threading
import time
import typing
import warnings
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from pastel_lite.envs import ACTION_NAMES, OBS_NAMES, env_info
from pastel_lite.pastel import PastelConfig, PastelState, init_state, propose, recommend_tree, step
from pastel_lite.trees import Tree
from pastel_lite.tree_formats import from_json, to_json, to_python

SCHEMA = "pastel-lite/labeling-session"
SCHEMA_VERSION = 1
CHOICES = ("left", "right", "same")
"""What a person can answer: the left tree is better, the right one is, or about the same."""
_DISPLAY = 0x5E55  # purpose key of the left/right coin's stream, apart from PASTEL's streams


def library_version() -> str:
    """Return the installed pastel-lite version ("unknown" when run from a bare checkout)."""
    try:
        return metadata.version("pastel-lite")
    except metadata.PackageNotFoundError:
        return "unknown"


def left_is_a(seed: int, t: int) -> bool:
    """The coin that places query `t + 1`'s tree `a` on the left, from the session's own stream.

    Pure in `(seed, t)` like PASTEL's own streams, so a replay or an undo places trees identically.
    """
    coin = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_DISPLAY, t)))
    return bool(coin.random() < 0.5)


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


# --- the log file --------------------------------------------------------------------------------


def _append(path: Path, record: dict) -> None:
    """Append one JSON line and force it to disk before returning."""
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _rewrite(path: Path, records: list[dict]) -> None:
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


def config_from_dict(cls: type, data: dict):
    """Rebuild a (nested) frozen config dataclass from `dataclasses.asdict` output."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {sorted(unknown)}; the log was written "
                         "by a different pastel_lite version")
    kwargs = {}
    for name, value in data.items():
        inner = [t for t in typing.get_args(hints[name]) or (hints[name],) if dataclasses.is_dataclass(t)]
        if isinstance(value, dict) and inner:
            value = config_from_dict(inner[0], value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


# --- the session ---------------------------------------------------------------------------------


class Speculation:
    """`step(state, pair, o)` for each answer `o` in turn, on a background thread.

    `step` is a pure function of its arguments (the evaluator's cache holds deterministic
    per-tree features), so a speculative result equals the direct call.
    """

    def __init__(self, state: PastelState, pair: tuple[int, int], answers=(1.0, 0.0, 0.5)) -> None:
        self.state, self.pair = state, pair
        self._todo = list(answers)
        self._running: float | None = None
        self._results: dict[float, PastelState] = {}
        self._cond = threading.Condition()
        threading.Thread(target=self._work, daemon=True).start()

    def _work(self) -> None:
        while True:
            with self._cond:
                if not self._todo:
                    self._running = None
                    self._cond.notify_all()
                    return
                o = self._running = self._todo.pop(0)
            try:
                result = step(self.state, self.pair, o)
            except Exception:  # the caller's own `step` call will raise it where it can be seen
                continue
            with self._cond:
                self._results[o] = result
                self._cond.notify_all()

    def result(self, o: float) -> PastelState:
        """The state after answer `o`: ready, awaited if running, else computed here and now."""
        with self._cond:
            self._todo = []
            self._cond.wait_for(lambda: o in self._results or self._running != o)
            if o in self._results:
                return self._results[o]
        return step(self.state, self.pair, o)

    def cancel(self) -> None:
        """Start no further step (a running one finishes in the background and is dropped)."""
        with self._cond:
            self._todo = []


class LabelingSession:
    """A PASTEL run driven by a person's answers, logged to `log_path` (JSON Lines).

    `pair` is the two trees now asked about in display order (left, right); which of them is the
    loop's `a` is a coin flip from the session's own rng, recorded in the log. With `speculate`,
    the next state for every possible answer is computed while the person reads (`Speculation`).
    """

    def __init__(self, env_id: str, log_path: str | os.PathLike, seed: int = 0,
                 config: PastelConfig | None = None, speculate: bool = False) -> None:
        env_info(env_id)
        path = Path(log_path)
        if path.exists() and path.stat().st_size > 0:
            raise ValueError(f"{path} already holds a session log; continue it with "
                             f"LabelingSession.resume({str(path)!r}) or choose a new log_path")
        config = config or PastelConfig()
        header = {"schema": SCHEMA, "version": SCHEMA_VERSION, "env_id": env_id, "seed": int(seed),
                  "config": dataclasses.asdict(config), "library_version": library_version(),
                  "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        path.parent.mkdir(parents=True, exist_ok=True)
        _rewrite(path, [header])
        self._start(path, header, config)
        self.speculate = speculate

    def _start(self, path: Path, header: dict, config: PastelConfig) -> None:
        self.log_path = path
        self.header = header
        self.env_id: str = header["env_id"]
        self.seed: int = header["seed"]
        self.config = config
        self.dropped = ""
        """Text of a cut-off last log line that `resume` dropped ("" if none)."""
        self.state: PastelState = init_state(self.env_id, config, seed=self.seed)
        self.history: list[Answer] = []
        self._states: list[PastelState] = []  # the state before each answer, for undo
        self._speculation: Speculation | None = None
        self._speculate = False
        self._next_pair()

    @property
    def speculate(self) -> bool:
        """If True, the next state for each possible answer is computed while the person reads."""
        return self._speculate

    @speculate.setter
    def speculate(self, on: bool) -> None:
        self._speculate = bool(on)
        self._next_pair()

    def _next_pair(self) -> None:
        if self._speculation is not None:
            self._speculation.cancel()
            self._speculation = None
        self._pair = None if self.done else propose(self.state)
        self._left_is_a = left_is_a(self.seed, self.t)
        if self._speculate and self._pair is not None:
            a, b = self._pair  # the likelier answer under the mean estimate is computed first
            likely_a = float(self.state.estimates.mean(axis=0) @ (self.state.F[a] - self.state.F[b])) >= 0
            self._speculation = Speculation(self.state, self._pair, (1.0, 0.0, 0.5) if likely_a else (0.0, 1.0, 0.5))

    @property
    def t(self) -> int:
        """Number of answers given so far."""
        return len(self.history)

    @property
    def n_queries(self) -> int:
        """The session's budget T of queries."""
        return self.state.config.queries(self.env_id)

    @property
    def done(self) -> bool:
        """True once all `n_queries` queries are answered."""
        return self.t >= self.n_queries

    @property
    def pair_index(self) -> tuple[int, int] | None:
        """Candidate indices of the current pair in display order (left, right); None when done."""
        if self._pair is None:
            return None
        i, k = self._pair
        return (i, k) if self._left_is_a else (k, i)

    @property
    def pair(self) -> tuple[Tree, Tree] | None:
        """The two trees now asked about, (left, right); None when done."""
        index = self.pair_index
        return None if index is None else (self.state.candidates[index[0]], self.state.candidates[index[1]])

    @property
    def pair_features(self) -> np.ndarray | None:
        """(2, 4) feature rows of `pair`, in display order; None when done."""
        index = self.pair_index
        return None if index is None else self.state.F[list(index)]

    def answer(self, choice: str) -> None:
        """Record `choice` ("left", "right" or "same") about `pair`, log it, move to the next pair."""
        if choice not in CHOICES:
            raise ValueError(f"choice must be one of {CHOICES}, got {choice!r}")
        if self._pair is None:
            raise ValueError(f"the session is done ({self.n_queries} queries answered); "
                             "see recommendation() or undo() the last answer")
        left, right = self.pair  # type: ignore[misc]
        record = Answer(self.t + 1, self._pair, left, right, self._left_is_a, choice, time.time())
        _append(self.log_path, record.to_record(self.env_id))
        self._apply(record)

    def _apply(self, record: Answer) -> None:
        self._states.append(self.state)
        if self._speculation is not None:
            self.state = self._speculation.result(record.o)
        else:
            self.state = step(self.state, self._pair, record.o)
        self.history.append(record)
        self._next_pair()

    def undo(self) -> None:
        """Take back the last answer: drop its log line (atomic rewrite) and return to its pair."""
        if not self.history:
            raise ValueError("nothing to undo: no answer has been given yet")
        records = [self.header] + [a.to_record(self.env_id) for a in self.history[:-1]]
        _rewrite(self.log_path, records)
        self.history.pop()
        self.state = self._states.pop()
        self._next_pair()

    def recommendation(self) -> Tree:
        """The tree the estimates vote for now."""
        return recommend_tree(self.state)[1]

    def export(self) -> tuple[Path, Path]:
        """Write the recommendation next to the log as `<log>.tree.json` and `<log>_policy.py`."""
        tree = self.recommendation()
        stem = self.log_path.with_suffix("")
        json_path = stem.with_name(stem.name + ".tree.json")
        py_path = stem.with_name(stem.name + "_policy.py")
        json_path.write_text(to_json(tree, env_id=self.env_id) + "\n", encoding="utf-8")
        py_path.write_text(to_python(tree, OBS_NAMES[self.env_id], ACTION_NAMES[self.env_id]),
                           encoding="utf-8")
        return json_path, py_path

    @classmethod
    def resume(cls, log_path: str | os.PathLike, env_id: str | None = None,
               speculate: bool = False) -> "LabelingSession":
        """Rebuild the session that wrote `log_path` by replaying its answers.

        With `env_id`, a log for another env raises `ValueError`. A cut-off last line is dropped
        from the file (with a warning; the text is kept in `.dropped`).
        """
        path = Path(log_path)
        header, records, dropped = read_log(path)
        if env_id is not None and header.get("env_id") != env_id:
            raise ValueError(f"{path} is a session for {header.get('env_id')!r}, not {env_id!r}; "
                             "pass the matching env_id or a log for this env")
        env_info(header.get("env_id"))
        self = cls.__new__(cls)
        self._start(path, header, config_from_dict(PastelConfig, header["config"]))
        for n, record in enumerate(records, start=1):
            try:
                answer = Answer.from_record(record)
            except (KeyError, IndexError, TypeError, ValueError) as exc:
                raise ValueError(f"{path} line {n + 1} is not a complete answer record ({exc!r})") from None
            self._replay(answer, n)
        if dropped:
            _rewrite(path, [header] + records)
            self.dropped = dropped
            warnings.warn(f"{path}: dropped a cut-off last line ({len(dropped)} characters, "
                          f"{dropped[:40]!r}...); resumed from {len(records)} complete answers",
                          stacklevel=2)
        self.speculate = speculate
        return self

    def _replay(self, record: Answer, n: int) -> None:
        if self.done:
            raise ValueError(f"{self.log_path} holds more answers than the session's "
                             f"{self.n_queries} queries")
        if (record.t, record.pair, record.left_is_a, (record.left, record.right)) != (
            n, self._pair, self._left_is_a, self.pair
        ):
            raise ValueError(
                f"{self.log_path} answer {n} was about candidates {record.pair}, but replaying "
                f"proposes {self._pair}: the log does not belong to this code/config "
                f"(written by pastel_lite {self.header.get('library_version')}, this is {library_version()})")
        if record.choice not in CHOICES:
            raise ValueError(f"{self.log_path} answer {n} has choice {record.choice!r}, not one of {CHOICES}")
        self._apply(record)

    def __repr__(self) -> str:
        return (f"LabelingSession({self.env_id!r}, {str(self.log_path)!r}, seed={self.seed}, "
                f"query {self.t}/{self.n_queries}{', done' if self.done else ''})")
