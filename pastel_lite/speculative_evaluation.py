"""Speculative adaptive rounds: each rollout plays a round and the next one, in one sequential pass.

The fast twin of `adaptive.adaptive_rollouts`, and it must return exactly what that function
returns (the same episodes per tree and the same rollouts; tests/test_evaluate.py checks it on
the shipped populations). Each rollout also plays the next round's episodes (the same episode
numbers, so the same common random numbers); a watch sees each episode as it ends and, once a
tree's round has ended and the rule stops the tree, stops that tree's next-round episodes. The
rule is then applied exactly as in the plain rounds (to the round, then to the trees it keeps,
on the next round). The price is the env-steps of stopped or unused episodes, returned as
`discarded`. It is `Evaluator(speculate=True)`, the default.
"""

from __future__ import annotations

import numpy as np

from pastel_lite.adaptive import AdaptiveConfig, EpisodeStore, RoundRollout, StopRule
from pastel_lite.rollout import EpisodeWatch, Rollouts
from pastel_lite.trees import Tree


def speculative_rollouts(
    trees: list[Tree], config: AdaptiveConfig, rollout: RoundRollout, stops: StopRule
) -> tuple[np.ndarray, Rollouts, int]:
    """Return `adaptive_rollouts(trees, config, rollout, stops)` and the env-steps it discarded."""
    n = np.zeros(len(trees), dtype=int)
    active = np.ones(len(trees), dtype=bool)
    store = EpisodeStore(len(trees), config.rho)
    discarded = 0
    while active.any():
        rows = np.flatnonzero(active)
        done = int(n[rows[0]])  # every active tree has played the same rounds
        k = config.round_size(done)
        ahead = config.round_size(done + k) if done + k < config.rho else 0
        watch = _round_watch(store, rows, done, k, ahead, stops) if ahead else None
        out, stopped = rollout([trees[i] for i in rows], k + ahead, done, watch)
        if stopped[:, :k].any():
            raise RuntimeError(
                "the speculative watch stopped an episode of the current round; "
                "it may stop only the next round's episodes (a bug in speculative_evaluation._round_watch)"
            )
        store.put(out, rows, np.arange(len(rows)), 0, k, done)
        n[rows] += k
        go_on = ~stops(store.returns[rows, : done + k], n[rows])
        active[rows] = go_on
        used = np.zeros(len(rows), dtype=bool)  # whose `ahead` episodes a feature uses
        if ahead and go_on.any() and not stopped[go_on].any():
            more = np.flatnonzero(go_on)
            store.put(out, rows[more], more, k, ahead, done + k)
            n[rows[more]] += ahead
            active[rows[more]] = ~stops(store.returns[rows[more], : done + k + ahead], n[rows[more]])
            used[more] = True
        # else a kept tree's `ahead` episode was stopped (the watch's rounding differed from the
        # rule's): every kept tree plays that round again in the next rollout
        if ahead:
            discarded += int(out.lengths[~used, k:].sum())
    return n, store.rollouts(), discarded


def _round_watch(
    store: EpisodeStore, rows: np.ndarray, done: int, k: int, ahead: int, stops: StopRule
) -> EpisodeWatch:
    """Return the rollout's watch: once all `k` round episodes of a tree have ended, apply the
    rule to its `done + k` episodes, and if it stops, stop the tree's `ahead` episodes."""
    seen = np.zeros((len(rows), k))
    left = np.full(len(rows), k)
    before = store.returns[rows, :done] if done else None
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
        stop = complete[stops(block, np.full(len(complete), done + k))]
        return (stop[:, None] * width + np.arange(k, width)).ravel() if len(stop) else None

    return watch
