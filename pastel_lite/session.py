"""A headless labelling session: a person answers tree-vs-tree queries, every answer is logged.

The log format (JSON Lines, an answer appended whole and fsynced or not at all, atomic rewrite on
undo, field-by-field checks on reading) lives in `pastel_lite.session_log`; its public names are
re-exported here. `LabelingSession.resume` replays the log through the same `propose`/`step`
loop and checks that every logged pair is the pair the replay proposes, so a resumed session is
exactly the session that wrote the log.

One writer per log: a session holds `<log>.lock` for its life. A newer session on the same log
in the same process (a re-run notebook cell) takes the log over and the older object refuses to
answer; a session in another process gets an error naming the holder.

`LabelingSession` is built from two bases beside this module: `session_view.SessionView` (the pair
shown, the left/right coin `left_is_a`, progress, speculation) and `session_replay.SessionReplay`
(`resume` and `latest`); this module holds its life: the log it writes, answer, undo, export,
close. Also beside it: `speculation` (the next state for each answer, computed while the person
reads), `session_claims` (which session of this process holds which log) and `session_files`
(the log's path, mark and header checks, and finding the newest log).
"""

from __future__ import annotations

import os
import threading
import time
import weakref
from pathlib import Path

from pastel_lite.envs import ACTION_NAMES, OBS_NAMES, env_info
from pastel_lite.pastel import PastelConfig, PastelState, init_state, recommend_tree, step
from pastel_lite.session_claims import _CLAIMS, _CLAIMS_GUARD, _Claim, _release
from pastel_lite.session_files import _log_path, _mark, _refuse_a_log
from pastel_lite.session_log import (  # the log format, re-exported for existing imports
    CHOICES,
    SCHEMA as SCHEMA,
    SCHEMA_VERSION as SCHEMA_VERSION,
    Answer,
    LogLock,
    LogScan as LogScan,
    append_damaged as append_damaged,
    append_record,
    check_seed,
    config_from_dict as config_from_dict,
    damage_hint as damage_hint,
    new_header,
    read_log as read_log,
    rewrite_log,
    scan_log as scan_log,
    write_atomic,
)
from pastel_lite.session_replay import SessionReplay
from pastel_lite.session_view import left_is_a as left_is_a
from pastel_lite.speculation import Speculation
from pastel_lite.tree_formats import to_json, to_python
from pastel_lite.trees import Tree

# --- the session ---------------------------------------------------------------------------------


class LabelingSession(SessionReplay):
    """A PASTEL run driven by a person's answers, logged to `log_path` (JSON Lines).

    `pair` is the two trees now asked about in display order (left, right); which of them is the
    loop's `a` is the session's own coin (`left_is_a`), recorded in the log. With `speculate`,
    the next state for every possible answer is computed while the person reads (`Speculation`).
    The session holds the log's lock until `close()` (or the end of a `with` block); answers and
    undos from several threads are applied one at a time.
    """

    def __init__(
        self,
        env_id: str,
        log_path: str | os.PathLike,
        seed: int = 0,
        config: PastelConfig | None = None,
        speculate: bool = False,
    ) -> None:
        env_info(env_id)
        seed = check_seed(seed)
        config = PastelConfig() if config is None else config
        if not isinstance(config, PastelConfig):
            raise ValueError(f"config must be a PastelConfig, got {type(config).__name__}")
        path = _log_path(log_path)
        _refuse_a_log(path)
        header = new_header(env_id, seed, config)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._begin(path)
        with _CLAIMS_GUARD:
            claim = _CLAIMS.get(self._key)
            if claim is not None and claim.holder() is not None:
                raise ValueError(f"{path} is in use by {claim.holder()!r} in this process")
        claim = _Claim(LogLock(path))
        try:
            _refuse_a_log(path)  # again, now that no other session can write one
            rewrite_log(path, [header])
            self._start(header, config)
            self._ends = [path.stat().st_size]
            self._log_mark = _mark(path)
            with _CLAIMS_GUARD:
                self._hold(claim)
        except BaseException:
            claim.lock.release()
            raise
        self.speculate = speculate

    def _begin(self, path: Path) -> None:
        """The attributes every session has before it holds its log."""
        self.log_path = path
        self._key = path.resolve()
        self._mutex = threading.RLock()
        self._token = object()
        self._ended: str | None = None  # why answer/undo are refused: closed or superseded
        self._finalizer: weakref.finalize | None = None
        self._speculation: Speculation | None = None
        self._speculate = False
        self._ends: list[int] = []  # byte offset just past the header and past each answer line
        self._log_mark = (0, 0, 0)

    def _hold(self, claim: _Claim) -> None:
        """Make this session the holder of `claim` (the caller has `_CLAIMS_GUARD`)."""
        claim.token, claim.session = self._token, weakref.ref(self)
        _CLAIMS[self._key] = claim
        self._finalizer = weakref.finalize(self, _release, self._key, claim, self._token)

    def _start(self, header: dict, config: PastelConfig) -> None:
        self.header = header
        self.env_id: str = header["env_id"]
        self.seed: int = header["seed"]
        self.config = config
        self.dropped = ""
        """Text that `resume` moved from the log to `<log>.damaged` ("" if none)."""
        self.state: PastelState = init_state(self.env_id, config, seed=self.seed)
        self.history: list[Answer] = []
        self._states: list[PastelState] = []  # the state before each answer, for undo
        self._next_pair()

    @property
    def closed(self) -> bool:
        """True once `close()` ran or a newer session took the log over (answer/undo refuse)."""
        return self._ended is not None

    def _check_open(self) -> None:
        if self._ended is not None:
            raise ValueError(self._ended)

    def _check_log(self) -> None:
        """Refuse to write if the log no longer ends where this session left it."""
        try:
            now = _mark(self.log_path)
        except FileNotFoundError:
            now = (0, -1, 0)
        if now != self._log_mark:
            size = self._ends[-1]
            raise ValueError(
                f"{self.log_path} changed outside this session (it has {max(now[1], 0)} bytes; this "
                f"session's {self.t} answers end at byte {size}): another program or an editor wrote "
                f"it. Nothing was written; LabelingSession.resume({str(self.log_path)!r}) continues "
                "from what the file holds"
            )

    def answer(self, choice: str, query: int | None = None) -> None:
        """Record `choice` ("left", "right" or "same") about `pair`, log it, move to the next pair.

        `query` is the 1-based number of the query the person was shown: if the session has moved
        on (another view answered it), the answer is refused rather than applied to a new pair.
        The answer is on disk when this returns; if writing fails, an `OSError` says it was not
        saved and the session stays at the same pair.
        """
        with self._mutex:
            self._check_open()
            if choice not in CHOICES:
                raise ValueError(f"choice must be one of {CHOICES}, got {choice!r}")
            if query is not None and (isinstance(query, bool) or not isinstance(query, int)):
                raise ValueError(f"query must be the 1-based query number shown, got {query!r}")
            if query is not None and query != self.t + 1:
                raise ValueError(
                    f"this view shows query {query} but the session is at query {self.t + 1}; "
                    "that answer was not recorded. Look at the pair shown now and answer again"
                )
            if self._pair is None:
                raise ValueError(
                    f"the session is done ({self.n_queries} queries answered); "
                    "see recommendation() or undo() the last answer"
                )
            self._check_log()
            left, right = self.pair  # type: ignore[misc]
            record = Answer(self.t + 1, self._pair, left, right, self._left_is_a, choice, time.time())
            try:
                end = append_record(self.log_path, record.to_record(self.env_id))
            except OSError:
                if _mark(self.log_path)[:2] == self._log_mark[:2]:  # cut back: same file, same size
                    self._log_mark = _mark(self.log_path)
                raise
            self._ends.append(end)
            self._log_mark = _mark(self.log_path)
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
        with self._mutex:
            self._check_open()
            if not self.history:
                raise ValueError("nothing to undo: no answer has been given yet")
            self._check_log()
            with open(self.log_path, "rb") as fh:
                kept = fh.read(self._ends[-2])  # the file's own bytes up to the answer before
            try:
                write_atomic(self.log_path, kept)
            except OSError as exc:
                raise OSError(
                    exc.errno,
                    f"the undo was NOT done: rewriting {self.log_path} failed "
                    f"({exc.strerror or exc}); the log still holds answer {self.t}",
                ) from exc
            self._ends.pop()
            self._log_mark = _mark(self.log_path)
            self.history.pop()
            self.state = self._states.pop()
            self._next_pair()

    def recommendation(self) -> Tree:
        """The tree PASTEL recommends now (`pastel.recommend_tree`)."""
        return recommend_tree(self.state)[1]

    def export(self) -> tuple[Path, Path]:
        """Write the recommendation next to the log as `<log>.tree.json` and `<log>_policy.py`.

        Each file is replaced atomically, so a failed write leaves the previous one (if any).
        """
        with self._mutex:
            tree = self.recommendation()
            stem = self.log_path.with_suffix("")
            json_path = stem.with_name(stem.name + ".tree.json")
            py_path = stem.with_name(stem.name + "_policy.py")
            write_atomic(json_path, (to_json(tree, env_id=self.env_id) + "\n").encode("utf-8"))
            source = to_python(tree, OBS_NAMES[self.env_id], ACTION_NAMES[self.env_id])
            write_atomic(py_path, source.encode("utf-8"))
            return json_path, py_path

    def close(self) -> None:
        """Release the log (its lock): answer and undo refuse from now on; resume to continue."""
        with self._mutex:
            if self._ended is None:
                self._end(
                    f"this session is closed; LabelingSession.resume({str(self.log_path)!r}) continues it"
                )

    def _end(self, why: str) -> None:
        """Refuse answers from now on, stop speculating and release the lock if still held."""
        self._ended = why
        if self._speculation is not None:
            self._speculation.cancel()
            self._speculation = None
        if self._finalizer is not None:
            self._finalizer()  # releases only if this session still holds the claim

    def __enter__(self) -> LabelingSession:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        status = ", closed" if self.closed else ""
        return (
            f"LabelingSession({self.env_id!r}, {str(self.log_path)!r}, seed={self.seed}, "
            f"query {self.t}/{self.n_queries}{', done' if self.done else ''}{status})"
        )
