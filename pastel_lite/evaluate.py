"""Feature evaluation of many trees at once: batched rollouts, a per-tree cache, adaptive stopping.

`Evaluator(env_id, adaptive=None)` rolls out a fixed number of episodes per tree; by default the
adaptive rule (paper Eq. 9-10, `adaptive.adaptive_rollouts`) decides how many. With
`speculate=True` (the default) the rounds run as `speculative_evaluation.speculative_rollouts`,
which must give the same episodes, hence the same features, in about half the sequential
rollouts (a good CartPole tree plays 16 + 8 episodes of 500 steps in one), for a few discarded
env-steps (`Evaluator.discarded_steps`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import numpy as np

from pastel_lite.adaptive import AdaptiveConfig, adaptive_rollouts, should_stop
from pastel_lite.envs import env_info
from pastel_lite.features import features_from_rollouts, return_score
from pastel_lite.rollout import EpisodeWatch, Rollouts, rollout_trees_watched
from pastel_lite.speculative_evaluation import speculative_rollouts
from pastel_lite.trees import Tree

__all__ = ["AdaptiveConfig", "Evaluator", "should_stop"]


class Evaluator:
    """Feature vectors of trees in one env, cached per tree; counts the episodes it spends.

    `adaptive=None` rolls out `n_episodes` for every tree; otherwise the adaptive rule decides
    (between `n_min` and `rho` episodes per tree; `adaptive.adaptive_rollouts`). `speculate` plays
    each adaptive round together with the next one (`speculative_evaluation.speculative_rollouts`:
    the same episodes and features, fewer sequential rollouts, some discarded env-steps).
    """

    def __init__(
        self,
        env_id: str,
        adaptive: AdaptiveConfig | None = AdaptiveConfig(),  # noqa: B008 (frozen, shared safely)
        seed: int = 0,
        n_episodes: int = 32,
        speculate: bool = True,
        rollouts: Callable[..., tuple[Rollouts, np.ndarray]] | None = None,
    ) -> None:
        env_info(env_id)
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
        self.env_id, self.adaptive, self.seed, self.n_episodes = env_id, adaptive, seed, n_episodes
        self.speculate = speculate
        self.rollouts = rollouts
        """What plays its rollouts, called as `rollout.rollout_trees_watched` is (None: that function;
        a `lockstep.Lockstep` slot plays them beside other runs', with the same results)."""
        self._features: dict[Tree, np.ndarray] = {}
        self._n: dict[Tree, int] = {}
        # The labelling session evaluates speculatively on a second thread; one lock keeps the
        # cache and the counters exact when both ask at once.
        self._lock = threading.Lock()
        self.episodes = 0
        """Episodes rolled out so far (summed over trees)."""
        self.env_steps = 0
        """Environment steps taken so far (summed over trees and episodes, discarded ones included)."""
        self.discarded_steps = 0
        """Of `env_steps`, those of speculative episodes whose outcome no feature uses."""
        self.cache_hits = 0
        """Requested trees that were already evaluated."""
        self.rollout_calls = 0
        """Batched `rollout_trees` calls made."""

    def __repr__(self) -> str:
        mode = "fixed" if self.adaptive is None else "adaptive"
        return f"Evaluator({self.env_id!r}, {mode}, {len(self._features)} trees cached)"

    def features(self, trees: Sequence[Tree]) -> np.ndarray:
        """Return the `(m, d)` feature matrix of `trees` (`d` the env's feature count), rolling out only
        the uncached ones."""
        with self._lock:
            new = list(dict.fromkeys(t for t in trees if t not in self._features))
            self.cache_hits += sum(t in self._features for t in trees)
            if new:
                self._evaluate(new)
            d = env_info(self.env_id).n_features
            return np.array([self._features[t] for t in trees], dtype=float).reshape(len(trees), d)

    @property
    def evaluated(self) -> list[Tree]:
        """Every tree evaluated so far, in the order it was first seen."""
        return list(self._features)

    def episodes_of(self, trees: Sequence[Tree]) -> np.ndarray:
        """Return the `(m,)` number of episodes each (already evaluated) tree was rolled out for."""
        return np.array([self._n[t] for t in trees], dtype=int)

    def stats(self) -> dict[str, int]:
        """Return the counters (trees, episodes, env_steps, discarded_steps, cache_hits, rollout_calls)."""
        return dict(
            trees=len(self._features),
            episodes=self.episodes,
            env_steps=self.env_steps,
            discarded_steps=self.discarded_steps,
            cache_hits=self.cache_hits,
            rollout_calls=self.rollout_calls,
        )

    def _rollout(
        self, trees: list[Tree], n_episodes: int, first_episode: int, watch: EpisodeWatch | None = None
    ) -> tuple[Rollouts, np.ndarray]:
        """Roll out and count the call and its env-steps (the caller counts the episodes it uses)."""
        play = rollout_trees_watched if self.rollouts is None else self.rollouts
        out, stopped = play(
            trees, self.env_id, n_episodes, seed=self.seed, first_episode=first_episode, watch=watch
        )
        self.rollout_calls += 1
        self.env_steps += int(out.lengths.sum())
        return out, stopped

    def _evaluate(self, trees: list[Tree]) -> None:
        if self.adaptive is None:
            n = np.full(len(trees), self.n_episodes)
            everything, _ = self._rollout(trees, self.n_episodes, 0)
        elif self.speculate:  # the fast twin of `adaptive_rollouts`: the same episodes
            n, everything, discarded = speculative_rollouts(trees, self.adaptive, self._rollout, self._stops)
            self.discarded_steps += discarded
        else:
            n, everything = adaptive_rollouts(trees, self.adaptive, self._rollout, self._stops)
        self.episodes += int(n.sum())
        for count in np.unique(n):
            rows = np.flatnonzero(n == count)
            F = features_from_rollouts([trees[i] for i in rows], everything.take(rows, count), self.env_id)
            for i, f in zip(rows, F):
                self._features[trees[i]], self._n[trees[i]] = f, int(count)

    def _stops(self, returns: np.ndarray, n: np.ndarray) -> np.ndarray:
        """`should_stop` on the mean return feature scale of `returns` `(m, n)`."""
        scaled = return_score(returns.mean(axis=1), self.env_id)  # the return feature's own [0, 1] scaling
        return should_stop(scaled, n, self.adaptive)
