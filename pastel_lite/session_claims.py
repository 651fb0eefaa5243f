"""Which session in this process writes which log: a claim holds the log's `LogLock`.

A newer session on the same log in the same process (a re-run notebook cell) takes the claim
over, lock and all, so the older session refuses to answer instead of failing on the lock.
"""

from __future__ import annotations

import dataclasses
import threading
import typing
import weakref
from pathlib import Path

from pastel_lite.log_lock import LogLock


@dataclasses.dataclass
class _Claim:
    """This process's lock on one log and the session that now writes it."""

    lock: LogLock
    token: object = None
    session: weakref.ref[typing.Any] | None = None  # the LabelingSession (no import: no cycle)

    def holder(self) -> typing.Any:
        """The live `LabelingSession` that holds the log, or None."""
        return None if self.session is None else self.session()


_CLAIMS: dict[Path, _Claim] = {}  # resolved log path -> this process's lock on it
_CLAIMS_GUARD = threading.Lock()  # taken after a session's own mutex, never before


def _release(key: Path, claim: _Claim, token: object) -> None:
    """Drop `claim` if the session with `token` still holds it (a superseded one does not)."""
    with _CLAIMS_GUARD:
        if claim.token is token:
            claim.lock.release()
            claim.token = claim.session = None
            if _CLAIMS.get(key) is claim:
                del _CLAIMS[key]
