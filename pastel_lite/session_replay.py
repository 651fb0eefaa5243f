"""Resuming a labelling session: replay its log through the PASTEL loop, then take the log over.

`SessionReplay` is a base of `session.LabelingSession`. `resume` rebuilds the session that wrote a
log by replaying every answer through the same `propose`/`step` loop and checking that each
logged pair (and its left/right placement) is the one the replay proposes, so a resumed session
is exactly the session that wrote the log. Damage is reported by line and field, or set apart in
`<log>.damaged` when asked; a session of this process on the same log is superseded.
"""

from __future__ import annotations

import contextlib
import os
import time
import warnings
from pathlib import Path
from typing import TypeVar

from pastel_lite.session_claims import _CLAIMS, _CLAIMS_GUARD, _Claim
from pastel_lite.session_files import _config_of, _log_path, _mark, _remove_stale_temps, latest_log
from pastel_lite.session_log import (
    UPTO,
    Answer,
    LogLock,
    LogScan,
    append_damaged,
    damage_hint,
    library_version,
    scan_log,
    write_atomic,
)
from pastel_lite.session_view import SessionView

_Session = TypeVar("_Session", bound="SessionReplay")


class SessionReplay(SessionView):
    """`resume` and `latest` of a labelling session; the rest of the session is `LabelingSession`'s.

    Relies on the session's `_begin`, `_start`, `_apply`, `_hold` and `_end`.
    """

    @classmethod
    def resume(
        cls: type[_Session],
        log_path: str | os.PathLike,
        env_id: str | None = None,
        speculate: bool = False,
        upto: str | None = None,
    ) -> _Session:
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

    def _take_over(self, claim: _Claim, old: SessionReplay | None, scan: LogScan) -> None:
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
