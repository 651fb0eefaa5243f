"""Feature evaluation of many trees at once: batched rollouts, a per-tree cache, adaptive stopping.

Adaptive evaluation (paper Eq. 9-10) rolls out every unfinished tree together in rounds (a
first round of `first` episodes, then `batch` each) and stops a tree once the UCB bonus on its
[0, 1]-scaled mean return is small enough; good trees get more episodes than bad ones. Every
round plays the same episode numbers for every tree it rolls out, so comparisons use common
random numbers. By default (`Evaluator(speculate=True)`) each rollout also plays the next round's
episodes and stops a tree's extra episodes as soon as the rule, applied to its finished round,
says stop: the same episodes decide, so the features are the same, in one sequential rollout
instead of two (a good CartPole tree plays 16 + 8 episodes of 500 steps), for a few discarded
env-steps (`Evaluator.discarded_steps`).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.features import features_from_rollouts, return_score
from pastel_lite.rollout import EpisodeWatch, Rollouts, rollout_trees_watched
from pastel_lite.trees import Tree


@dataclass(frozen=True)
class AdaptiveConfig:
    """Adaptive stopping rule constants (docs/DESIGN.md, "Adaptive evaluation"; c, batch, first tuned)."""

    c: float = 0.6
    """Width of the UCB bonus `c sqrt(ln n / n)`. Tuned from 1: with c = 1 no tree of the shipped
    populations stops before rho (0-0.3% saved); 0.6 saves ~30% env-steps, Spearman >= 0.99."""
    eps_base: float = 0.5
    """Tolerance on the bonus for a tree with scaled return 0."""
    eps_scale: float = 1.0
    """How much the tolerance shrinks as the optimistic return grows: `eps_base / (1 + eps_scale R~)`."""
    n_min: int = 4
    """Fewest episodes per tree (>= 3: with n = 1, ln n = 0 would stop at once)."""
    rho: int = 32
    """Most episodes per tree."""
    batch: int = 8
    """Episodes per round for every unfinished tree. Tuned from 4: each round is a sequential
    rollout (up to 500 CartPole steps), so 8 halves the rounds for nearly the same saving."""
    first: int | None = 16
    """Episodes in the first round (`None`: `batch`); later rounds play `batch`. 16 from 8: a good
    CartPole tree needs 24 episodes, and every round costs a sequential rollout of up to 500
    steps (~27 ms however few rows), so 16 + 8 takes 2 rounds instead of 3 for 0.7% more steps
    (docs/DECISIONS.md, "Adaptive evaluation"). The speculative `Evaluator` plays both of those
    rounds in one rollout."""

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


class Evaluator:
    """Feature vectors of trees in one env, cached per tree; counts the episodes it spends.

    `adaptive=None` rolls out `n_episodes` for every tree; otherwise the adaptive rule decides
    (between `n_min` and `rho` episodes per tree). `speculate` plays each adaptive round together
    with the next one (same features, fewer sequential rollouts, some discarded env-steps).
    """

    def __init__(
        self,
        env_id: str,
        adaptive: AdaptiveConfig | None = AdaptiveConfig(),
        seed: int = 0,
        n_episodes: int = 32,
        speculate: bool = True,
    ) -> None:
        env_info(env_id)
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be at least 1, got {n_episodes}")
        self.env_id, self.adaptive, self.seed, self.n_episodes = env_id, adaptive, seed, n_episodes
        self.speculate = speculate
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
        out, stopped = rollout_trees_watched(
            trees, self.env_id, n_episodes, seed=self.seed, first_episode=first_episode, watch=watch
        )
        self.rollout_calls += 1
        self.env_steps += int(out.lengths.sum())
        return out, stopped

    def _evaluate(self, trees: list[Tree]) -> None:
        if self.adaptive is None:
            n = np.full(len(trees), self.n_episodes)
            everything, _ = self._rollout(trees, self.n_episodes, 0)
            self.episodes += everything.returns.size
        else:
            n, everything = self._adaptive_rollouts(trees, self.adaptive)
        for count in np.unique(n):
            rows = np.flatnonzero(n == count)
            F = features_from_rollouts([trees[i] for i in rows], everything.take(rows, count), self.env_id)
            for i, f in zip(rows, F):
                self._features[trees[i]], self._n[trees[i]] = f, int(count)

    def _adaptive_rollouts(self, trees: list[Tree], cfg: AdaptiveConfig) -> tuple[np.ndarray, Rollouts]:
        """Roll out in rounds until every tree stops; return episodes per tree and all rollouts.

        The returned arrays have `rho` episode columns; row `i` is filled up to `n[i]`. With
        `speculate`, each rollout plays a round and the next (`ahead`) episodes; the rule is applied
        exactly as without (to the round, then to the trees it keeps, on the next round), and the
        `_watch` stops a tree's `ahead` episodes once its round says stop.
        """
        n = np.zeros(len(trees), dtype=int)
        active = np.ones(len(trees), dtype=bool)
        store: dict[str, np.ndarray | None] = {}
        shape = (len(trees), cfg.rho)
        while active.any():
            rows = np.flatnonzero(active)
            done = int(n[rows[0]])  # every active tree has played the same rounds
            k = cfg.round_size(done)
            ahead = cfg.round_size(done + k) if self.speculate and done + k < cfg.rho else 0
            watch = self._watch(store, rows, done, k, ahead, cfg) if ahead else None
            out, stopped = self._rollout([trees[i] for i in rows], k + ahead, done, watch)
            if stopped[:, :k].any():  # an invariant of `_watch`, checked even under `python -O`
                raise RuntimeError(
                    "the speculative watch stopped an episode of the current round; "
                    "it may stop only the next round's episodes (a bug in Evaluator._watch)"
                )
            _keep(store, out, rows, np.arange(len(rows)), 0, k, done, shape)
            n[rows] += k
            self.episodes += len(rows) * k
            go_on = ~self._stops(store["returns"][rows, : done + k], n[rows], cfg)
            active[rows] = go_on
            used = np.zeros(len(rows), dtype=bool)  # whose `ahead` episodes a feature uses
            if ahead and go_on.any() and not stopped[go_on].any():
                more = np.flatnonzero(go_on)
                _keep(store, out, rows[more], more, k, ahead, done + k, shape)
                n[rows[more]] += ahead
                self.episodes += len(more) * ahead
                active[rows[more]] = ~self._stops(
                    store["returns"][rows[more], : done + k + ahead], n[rows[more]], cfg
                )
                used[more] = True
            # else a kept tree's `ahead` episode was stopped (the watch's rounding differed from
            # the rule's): every kept tree plays that round again in the next rollout
            if ahead:
                self.discarded_steps += int(out.lengths[~used, k:].sum())
        return n, dataclasses.replace(out, **store)

    def _stops(self, returns: np.ndarray, n: np.ndarray, cfg: AdaptiveConfig) -> np.ndarray:
        """`should_stop` on the mean return feature scale of `returns` `(m, n)`."""
        scaled = return_score(returns.mean(axis=1), self.env_id)  # the return feature's own [0, 1] scaling
        return should_stop(scaled, n, cfg)

    def _watch(
        self, store: dict, rows: np.ndarray, done: int, k: int, ahead: int, cfg: AdaptiveConfig
    ) -> EpisodeWatch:
        """Return the rollout's watch: once all `k` round episodes of a tree have ended, apply the
        rule to its `done + k` episodes, and if it stops, stop the tree's `ahead` episodes."""
        seen = np.zeros((len(rows), k))
        left = np.full(len(rows), k)
        before = store["returns"][rows, :done] if done else None
        width = k + ahead

        def watch(tree: np.ndarray, episode: np.ndarray, returns: np.ndarray) -> np.ndarray | None:
            in_round = episode < k
            if not in_round.any():
                return None
            tree, episode = tree[in_round], episode[in_round]
            seen[tree, episode] = returns[in_round]
            left[:] -= np.bincount(tree, minlength=len(left))
            complete = np.unique(tree[left[tree] == 0])
            if not len(complete):
                return None
            block = seen[complete] if before is None else np.hstack([before[complete], seen[complete]])
            stop = complete[self._stops(block, np.full(len(complete), done + k), cfg)]
            return (stop[:, None] * width + np.arange(k, width)).ravel() if len(stop) else None

        return watch


def _keep(
    store: dict,
    out: Rollouts,
    rows: np.ndarray,
    took: np.ndarray,
    start: int,
    k: int,
    done: int,
    shape: tuple[int, int],
) -> None:
    """Copy episodes `start .. start + k - 1` of rollout rows `took` into `store` rows `rows`, columns
    `done .. done + k - 1` (each field's array, `shape` = (trees, rho), is made on first use)."""
    for f in dataclasses.fields(out):
        value = getattr(out, f.name)
        if value is None:
            store[f.name] = None
            continue
        if f.name not in store:
            store[f.name] = np.zeros(shape + value.shape[2:], value.dtype)
        store[f.name][rows, done : done + k] = value[took, start : start + k]
