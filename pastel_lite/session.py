"""A headless labelling session: a person answers tree-vs-tree queries, every answer is logged.

The log format (JSON Lines, an answer appended whole and fsynced or not at all, atomic rewrite on
undo, field-by-field checks on reading) lives in `pastel_lite.session_log`; its public names are
re-exported here. `LabelingSession.resume` replays the log through the same `propose`/`step`
loop and checks that every logged pair is the pair the replay proposes, so a resumed session is
exactly the session that wrote the log.

One writer per log: a session holds `<log>.lock` for its life. A newer session on the same log
in the same process (a re-run notebook cell) takes the log over and the older object refuses to
answer; a session in another process gets an error naming the holder.

Beside this module: `speculation` (the next state for each answer, computed while the person
reads), `session_claims` (which session of this process holds which log) and `session_files`
(the log's path, mark and header checks, and finding the newest log).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import warnings
import weakref
from pathlib import Path

import numpy as np

from pastel_lite import seeding
from pastel_lite.envs import ACTION_NAMES, OBS_NAMES, env_info
from pastel_lite.pastel import PastelConfig, PastelState, init_state, propose, recommend_tree, step
from pastel_lite.session_claims import _CLAIMS, _CLAIMS_GUARD, _Claim, _release
from pastel_lite.session_files import (
    _config_of,
    _log_path,
    _mark,
    _refuse_a_log,
    _remove_stale_temps,
    latest_log,
)
from pastel_lite.session_log import (  # the log format, re-exported for existing imports
    CHOICES,
    SCHEMA as SCHEMA,
    SCHEMA_VERSION as SCHEMA_VERSION,
    UPTO,
    Answer,
    LogLock,
    LogScan,
    append_damaged as append_damaged,
    append_record,
    check_seed,
    config_from_dict as config_from_dict,
    damage_hint,
    library_version,
    new_header,
    read_log as read_log,
    rewrite_log,
    scan_log,
    write_atomic,
)
from pastel_lite.speculation import Speculation
from pastel_lite.tree_formats import to_json, to_python
from pastel_lite.trees import Tree


def left_is_a(seed: int, t: int) -> bool:
    """The coin that places query `t + 1`'s tree `a` on the left, from the session's own stream.

    Pure in `(seed, t)` like PASTEL's own streams, so a replay or an undo places trees identically.
    """
    return bool(seeding.stream(seed, seeding.DISPLAY, t).random() < 0.5)


# --- the session ---------------------------------------------------------------------------------


class LabelingSession:
    """A PASTEL run driven by a person's answers, logged to `log_path` (JSON Lines).

    `pair` is the two trees now asked about in display order (left, right); which of them is the
    loop's `a` is a coin flip from the session's own rng, recorded in the log. With `speculate`,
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
            self._speculation = Speculation(
                self.state, self._pair, (1.0, 0.0, 0.5) if likely_a else (0.0, 1.0, 0.5)
            )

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

    @classmethod
    def resume(
        cls,
        log_path: str | os.PathLike,
        env_id: str | None = None,
        speculate: bool = False,
        upto: str | None = None,
    ) -> LabelingSession:
        """Rebuild the session that wrote `log_path` by replaying its answers.

        With `env_id`, a log for another env raises `ValueError`. A cut-off last line is moved to
        `<log>.damaged` (with a warning; the text is kept in `.dropped`). A log damaged anywhere
        else raises a `ValueError` naming the line and field, unless `upto="last_good"`: then the
        answers before the first damaged line are resumed and the rest is moved, verbatim, to
        `<log>.damaged`. A session of this process on the same log is superseded (it refuses
        answers from then on); one in another process makes this raise, naming it.
        """
        path = _log_path(log_path)
        if upto not in UPTO:
            raise ValueError(f"upto must be one of {UPTO}, got {upto!r}")
        if not path.is_file():
            raise ValueError(
                f"no session log at {path}; start one with LabelingSession(env_id, {str(path)!r})"
            )
        self = cls.__new__(cls)
        self._begin(path)
        with _CLAIMS_GUARD:
            claim = _CLAIMS.get(self._key)
            old = None if claim is None else claim.holder()
        if old is None:
            claim = _Claim(LogLock(path))
        try:
            scan = self._replay_log(scan_log(path, upto), env_id, upto)
            with old._mutex if old is not None else contextlib.nullcontext():
                self._take_over(claim, old, scan)
        except BaseException:
            if old is None:
                claim.lock.release()
            raise
        self.speculate = speculate
        return self

    def _replay_log(self, scan: LogScan, env_id: str | None, upto: str | None) -> LogScan:
        """Replay `scan`'s answers; with `upto`, stop at the first one the replay does not match."""
        path, header = self.log_path, scan.header
        if env_id is not None and header["env_id"] != env_id:
            raise ValueError(
                f"{path} is a session for {header['env_id']!r}, not {env_id!r}; "
                "pass the matching env_id or a log for this env"
            )
        self._start(header, _config_of(path, header))
        for n, record in enumerate(scan.records, start=1):
            answer = Answer.from_record(record)
            problem = self._replay_problem(answer, n)
            if problem:
                line = scan.lines[n]
                if upto is None:
                    raise ValueError(f"{path} line {line}, {problem}; {damage_hint(path, n - 1, line)}")
                scan.cut, scan.problem = scan.starts[n], f"line {line}, {problem}"
                del scan.records[n - 1 :], scan.lines[n:], scan.starts[n:], scan.ends[n:]
                break
            self._apply(answer)
        return scan

    def _take_over(self, claim: _Claim, old: LabelingSession | None, scan: LogScan) -> None:
        """Repair the log if `scan` set lines apart, supersede `old`, hold `claim`."""
        path = self.log_path
        if old is not None and (
            claim.token is not old._token
            or _mark(path) != (scan.stat.st_ino, scan.stat.st_size, scan.stat.st_mtime_ns)
        ):
            raise ValueError(
                f"{path} changed while it was being resumed (the earlier session on it in "
                "this process answered or closed meanwhile); resume it again"
            )
        _remove_stale_temps(path)
        if scan.dropped:
            damaged = append_damaged(path, scan.dropped)
            write_atomic(path, scan.data[: scan.ends[-1]])
            self.dropped = scan.dropped.decode("utf-8", errors="replace")
            warnings.warn(
                f"{path}: {scan.problem}; resumed from the {len(scan.records)} answer(s) before "
                f"it and moved the rest ({len(scan.dropped)} bytes, verbatim) to {damaged}",
                stacklevel=3,
            )
        self._ends = list(scan.ends)
        self._log_mark = _mark(path)
        with _CLAIMS_GUARD:
            self._hold(claim)
        if old is not None:  # after the claim moved, so ending `old` does not release the lock
            old._end(
                f"this session was superseded by a newer session on {path} (resumed at "
                f"{time.strftime('%H:%M:%S')}); answer in that one: re-run from the newest widget"
            )

    def _replay_problem(self, record: Answer, n: int) -> str:
        """Why logged answer `n` is not what the replay asks (`""` if it is)."""
        if self.done:
            return f"answer {n} is one more than the session's {self.n_queries} queries"
        logged = (record.pair, record.left_is_a, (record.left, record.right))
        if logged != (self._pair, self._left_is_a, self.pair):
            return (
                f"answer {n} was about candidates {record.pair}, but replaying proposes {self._pair}: "
                f"the line was edited, or the log does not belong to this code/config (written by "
                f"pastel_lite {self.header.get('library_version')}, this is {library_version()})"
            )
        return ""

    @staticmethod
    def latest(env_id: str, directory: str | os.PathLike) -> Path | None:
        """The newest unfinished log for `env_id` in `directory` (`*.jsonl`), or None.

        Newest by the header's `created` time, then by modification time. Finished logs (all
        queries answered) and other envs' logs are ignored; a file that cannot be read as a log
        is skipped with a warning naming it. Pass the result to `LabelingSession.resume`.
        """
        return latest_log(env_id, directory)

    def __repr__(self) -> str:
        status = ", closed" if self.closed else ""
        return (
            f"LabelingSession({self.env_id!r}, {str(self.log_path)!r}, seed={self.seed}, "
            f"query {self.t}/{self.n_queries}{', done' if self.done else ''}{status})"
        )
