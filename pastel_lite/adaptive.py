"""The adaptive stopping rule (paper Eq. 9-10) and the plain rounds that apply it.

Every unfinished tree plays a round of episodes (a first round of `first` episodes, then `batch`
each); a tree stops once the UCB bonus on its [0, 1]-scaled mean return is small enough, or at
`rho` episodes. Good trees get more episodes than bad ones. Every round plays the same episode
numbers for every tree it rolls out, so comparisons use common random numbers. `adaptive_rollouts`
is the rule as written; `speculative_evaluation.speculative_rollouts` is its faster twin and
must return the same episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pastel_lite.rollout import EpisodeWatch, Rollouts
from pastel_lite.trees import Tree

RoundRollout = Callable[[list[Tree], int, int, "EpisodeWatch | None"], tuple[Rollouts, np.ndarray]]
"""`rollout(trees, n_episodes, first_episode, watch) -> (rollouts, stopped)`, as
`rollout.rollout_trees_watched` with the evaluator's env and seed."""

StopRule = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""`stops(returns (m, n), n (m,)) -> (m,)` bool: `should_stop` on the trees' scaled mean returns."""


@dataclass(frozen=True)
class AdaptiveConfig:
    """Adaptive stopping rule constants (docs/DESIGN.md and docs/DECISIONS.md, "Adaptive evaluation")."""

    c: float = 0.6
    """Width of the UCB bonus `c sqrt(ln n / n)` (the first design had 1)."""
    eps_base: float = 0.5
    """Tolerance on the bonus for a tree with scaled return 0."""
    eps_scale: float = 1.0
    """How much the tolerance shrinks as the optimistic return grows: `eps_base / (1 + eps_scale R~)`."""
    n_min: int = 4
    """Fewest episodes per tree (>= 3: with n = 1, ln n = 0 would stop at once)."""
    rho: int = 32
    """Most episodes per tree."""
    batch: int = 8
    """Episodes per round after the first, for every unfinished tree."""
    first: int | None = 16
    """Episodes in the first round (`None`: `batch`)."""

    def __post_init__(self) -> None:
        if not 3 <= self.n_min <= self.rho:
            raise ValueError(f"need 3 <= n_min <= rho, got n_min={self.n_min}, rho={self.rho}")
        if self.batch < 1 or self.c < 0 or self.eps_base <= 0 or self.eps_scale < 0:
            raise ValueError("need batch >= 1, c >= 0, eps_base > 0 and eps_scale >= 0")
        if self.first is not None and self.first < 1:
            raise ValueError(f"need first >= 1 (or None for batch), got first={self.first}")

    def round_size(self, done: int) -> int:
        """Return the episodes of the round after `done` episodes (the first round, then `batch`)."""
        size = self.batch if done or self.first is None else self.first
        return min(size, self.rho - done)


def should_stop(scaled_mean: np.ndarray, n: np.ndarray, config: AdaptiveConfig) -> np.ndarray:
    """Return `(m,)` bool: stop rolling out trees with mean scaled return `(m,)` after `n` episodes.

    >>> should_stop(np.array([0.0, 1.0]), np.array([16, 16]), AdaptiveConfig(c=0.6, rho=64)).tolist()
    [True, False]
    """
    n = np.asarray(n, dtype=float)
    bonus = config.c * np.sqrt(np.log(n) / n)
    optimistic = np.asarray(scaled_mean, dtype=float) + bonus
    settled = bonus <= config.eps_base / (1 + config.eps_scale * optimistic)
    return (settled & (n >= config.n_min)) | (n >= config.rho)


def adaptive_rollouts(
    trees: list[Tree], config: AdaptiveConfig, rollout: RoundRollout, stops: StopRule
) -> tuple[np.ndarray, Rollouts]:
    """Roll out in rounds until every tree stops; return `(m,)` episodes per tree and all rollouts.

    The rule as written: each round rolls out the next `round_size` episodes of every unfinished
    tree, then `stops` decides on all of each tree's episodes so far. The rollouts have `rho`
    episode columns; row `i` is filled up to `n[i]`.
    """
    n = np.zeros(len(trees), dtype=int)
    active = np.ones(len(trees), dtype=bool)
    store = EpisodeStore(len(trees), config.rho)
    while active.any():
        rows = np.flatnonzero(active)
        done = int(n[rows[0]])  # every active tree has played the same rounds
        k = config.round_size(done)
        out, _ = rollout([trees[i] for i in rows], k, done, None)
        store.put(out, rows, np.arange(len(rows)), 0, k, done)
        n[rows] += k
        active[rows] = ~stops(store.returns[rows, : done + k], n[rows])
    return n, store.rollouts()


class EpisodeStore:
    """Every tree's episodes so far: each `Rollouts` field as a `(trees, rho, ...)` array."""

    def __init__(self, n_trees: int, rho: int) -> None:
        self.shape = (n_trees, rho)
        self._fields: dict[str, np.ndarray | None] = {}

    @property
    def returns(self) -> np.ndarray:
        """The `(trees, rho)` returns stored so far (zero where nothing is stored yet)."""
        return self._fields["returns"]

    def put(self, out: Rollouts, rows: np.ndarray, took: np.ndarray, start: int, k: int, done: int) -> None:
        """Copy episodes `start .. start + k - 1` of rollout rows `took` into store rows `rows`,
        columns `done .. done + k - 1`."""
        for f in dataclasses.fields(out):
            value = getattr(out, f.name)
            if value is None:
                self._fields[f.name] = None
                continue
            if f.name not in self._fields:
                self._fields[f.name] = np.zeros(self.shape + value.shape[2:], value.dtype)
            self._fields[f.name][rows, done : done + k] = value[took, start : start + k]

    def rollouts(self) -> Rollouts:
        """Return the stored episodes as one `Rollouts` with `rho` episode columns."""
        return Rollouts(**self._fields)
