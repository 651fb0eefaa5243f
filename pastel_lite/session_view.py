"""What a labelling session shows: the current pair in display order, progress, speculation.

`SessionView` is a base of `session.LabelingSession`: it reads the session's `state`, `history`,
`seed` and current pair (`_pair`, proposed by `_next_pair`) and knows nothing of the log.
Which tree of a pair is shown on the left is `left_is_a`, a pure function of `(seed, t)`.
"""

from __future__ import annotations

import numpy as np

from pastel_lite import seeding
from pastel_lite.pastel import PastelState, propose
from pastel_lite.session_log import Answer
from pastel_lite.speculation import Speculation
from pastel_lite.trees import Tree


def left_is_a(seed: int, t: int) -> bool:
    """The coin that places query `t + 1`'s tree `a` on the left, from the session's own stream.

    Pure in `(seed, t)` like PASTEL's own streams, so a replay or an undo places trees identically.
    """
    return bool(seeding.stream(seed, seeding.DISPLAY, t).random() < 0.5)


class SessionView:
    """The query a labelling session shows now, and the next states computed while a person reads.

    `pair` is the two trees asked about in display order (left, right); which of them is the
    loop's `a` is the coin `left_is_a(seed, t)`, recorded in the log. With `speculate`, the next
    state for every possible answer is computed in the background (`Speculation`).
    """

    seed: int
    state: PastelState
    history: list[Answer]
    _pair: tuple[int, int] | None
    _left_is_a: bool
    _speculate: bool
    _speculation: Speculation | None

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
        """Propose the pair of query `t + 1` (None when done), place it, restart speculation."""
        self._pair = None if self.done else propose(self.state)
        self._left_is_a = left_is_a(self.seed, self.t)
        self._restart_speculation()

    def _restart_speculation(self) -> None:
        """Drop any speculation and, if on, speculate on the current pair."""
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
