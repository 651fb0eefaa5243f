"""A headless labelling session: a person answers tree-vs-tree queries, every answer is logged.

The log format (JSON Lines, flush + fsync per answer, atomic rewrite on undo) lives in
`pastel_lite.session_log`; its public names are re-exported here. `LabelingSession.resume` replays
the log through the same `propose`/`step` loop and checks that every logged pair is the pair the
replay proposes, so a resumed session is exactly the session that wrote the log.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from pathlib import Path

import numpy as np

from pastel_lite.envs import ACTION_NAMES, OBS_NAMES, env_info
from pastel_lite.pastel import PastelConfig, PastelState, _stream, init_state, propose, recommend_tree, step
from pastel_lite.session_log import (  # the log format, re-exported for existing imports
    CHOICES, SCHEMA, SCHEMA_VERSION, Answer, append_record, config_from_dict,  # noqa: F401
    library_version, new_header, read_log, rewrite_log,
)
from pastel_lite.tree_formats import to_json, to_python
from pastel_lite.trees import Tree

_DISPLAY = 0x5E55  # purpose key of the left/right coin's stream, apart from PASTEL's streams


def left_is_a(seed: int, t: int) -> bool:
    """The coin that places query `t + 1`'s tree `a` on the left, from the session's own stream.

    Pure in `(seed, t)` like PASTEL's own streams, so a replay or an undo places trees identically.
    """
    return bool(_stream(seed, _DISPLAY, t).random() < 0.5)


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
        header = new_header(env_id, seed, config)
        path.parent.mkdir(parents=True, exist_ok=True)
        rewrite_log(path, [header])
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
        if bool(on) != self._speculate:
            self._speculate = bool(on)
            self._restart_speculation()

    def _next_pair(self) -> None:
        self._pair = None if self.done else propose(self.state)
        self._left_is_a = left_is_a(self.seed, self.t)
        self._restart_speculation()

    def _restart_speculation(self) -> None:
        if self._speculation is not None:
            self._speculation.cancel()
            self._speculation = None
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
        append_record(self.log_path, record.to_record(self.env_id))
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
        rewrite_log(self.log_path, records)
        self.history.pop()
        self.state = self._states.pop()
        self._next_pair()

    def recommendation(self) -> Tree:
        """The tree PASTEL recommends now (`pastel.recommend_tree`)."""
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
            rewrite_log(path, [header] + records)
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
