"""Batched rollouts: every tree × episode is one row of a single numpy vector env.

Common random numbers: episode `i` (counting from `first_episode`) starts from seed `seed + i`
for every tree, the start `gymnasium.make(env_id).reset(seed=seed + i)` gives. The step loops
and their speed are `vector_rows`'; this module is the public API over them (trees in, per-tree
`Rollouts` out). `rollout_trees_watched` also reports each episode as it ends and stops the
episodes its watch names (the speculative evaluation's next round); every episode it does not
stop must come out exactly as without a watch (`rollout_trees`, its plain version; tested).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.trees import Tree, compile_trees, validate
from pastel_lite.vector_rows import (  # noqa: F401  (re-exported: the row loops used to live here)
    COMPACT_BELOW,
    MAX_ROWS,
    Binder,
    Policy,
    RowPolicy,
    RowWatch,
    checked_binder,
    chunked_rows,
    rollout_rows,
)

__all__ = [
    "EpisodeWatch", "Policy", "RolloutRequest", "Rollouts", "episode_returns", "rollout_many",
    "rollout_policy", "rollout_rows", "rollout_trees", "rollout_trees_watched",
]  # fmt: skip


@dataclass(frozen=True)
class Rollouts:
    """Per-episode outcomes of `m` policies over the same `n_episodes` episodes."""

    returns: np.ndarray  # (m, n_episodes) float
    lengths: np.ndarray  # (m, n_episodes) int, steps taken
    lane_changes: np.ndarray | None = None  # (m, n_episodes) int, steps with a_t != a_{t-1}
    lane_distance: np.ndarray | None = None  # (m, n_episodes, 3) float, road driven per lane

    def __repr__(self) -> str:
        m, n = self.returns.shape
        return f"Rollouts({m} policies x {n} episodes, mean return {self.returns.mean():.4g})"

    def take(self, rows: np.ndarray, n_episodes: int | None = None) -> Rollouts:
        """Return policies `rows` of every per-episode array, their first `n_episodes` (None: all)."""
        episodes = slice(n_episodes)
        return dataclasses.replace(
            self,
            **{
                f.name: getattr(self, f.name)[rows, episodes]
                for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None
            },
        )


@lru_cache(maxsize=1 << 16)
def _validated(tree: Tree, env_id: str) -> Tree:
    """`validate`, remembered: the EA rolls out the same trees again and again."""
    return validate(tree, env_id)


def _check_episodes(env_id: str, n_episodes: int) -> None:
    env_info(env_id)
    is_int = isinstance(n_episodes, (int, np.integer)) and not isinstance(n_episodes, bool)
    if not is_int or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive int, got {n_episodes!r}")


def _to_rollouts(merged: dict, m: int, n_episodes: int) -> Rollouts:
    shaped = {k: v.reshape(m, n_episodes, *v.shape[1:]) for k, v in merged.items()}
    return Rollouts(**shaped)


EpisodeWatch = Callable[[np.ndarray, np.ndarray, np.ndarray], "np.ndarray | None"]
"""`watch(tree (k,), episode (k,), returns (k,)) -> cancel`, called on each step where episodes
ended: tree `tree[i]`'s episode `episode[i]` (counted from the rollout's first) returned
`returns[i]`. It returns the episodes to stop as flat indices `tree * n_episodes + episode`
(or None)."""


def rollout_trees(
    trees: Sequence[Tree], env_id: str, n_episodes: int, seed: int = 0, first_episode: int = 0
) -> Rollouts:
    """Roll out every tree for episodes `first_episode .. first_episode + n_episodes - 1`.

    All `m × n_episodes` rows (tree-major, deepest tree first) share one vector env and one
    compiled node table.
    """
    return rollout_trees_watched(trees, env_id, n_episodes, seed, first_episode)[0]


def rollout_trees_watched(
    trees: Sequence[Tree],
    env_id: str,
    n_episodes: int,
    seed: int = 0,
    first_episode: int = 0,
    watch: EpisodeWatch | None = None,
) -> tuple[Rollouts, np.ndarray]:
    """`rollout_trees` that may stop episodes mid-rollout; also returns the `(m, n_episodes)` stop mask.

    `watch` sees every episode as it ends and names episodes to stop (see `EpisodeWatch`); the
    mask marks every episode it named (some may have ended before). A stopped episode's `lengths`
    entry is the steps it took (so `lengths.sum()` stays the env-steps spent); its other entries
    are partial, to be discarded. Every episode it did not name has the outcome `rollout_trees`
    gives: rows do not interact.
    """
    return rollout_many([RolloutRequest(list(trees), env_id, n_episodes, seed, first_episode, watch)])[0]


@dataclass(frozen=True)
class RolloutRequest:
    """The arguments of one `rollout_trees_watched` call, to be played beside others (`rollout_many`)."""

    trees: Sequence[Tree]
    env_id: str
    n_episodes: int
    seed: int = 0
    first_episode: int = 0
    watch: EpisodeWatch | None = None


def rollout_many(requests: Sequence[RolloutRequest]) -> list[tuple[Rollouts, np.ndarray]]:
    """Return `rollout_trees_watched(*request)` for each request, all played in one pass per env.

    The requests' rows share one vector env and one compiled node table (deepest trees first,
    each request's rows in the order its own call would play them), so gymnasium's fixed cost per
    step is paid once for all of them (docs/DECISIONS.md, "Runs in lockstep"); rows do not
    interact, so each request gets exactly what its own call gives. Each watch sees only its own
    request's episodes. Requests of different envs are played one env after the other.
    """
    out: list = [None] * len(requests)
    for env_id in dict.fromkeys(r.env_id for r in requests):
        part = [i for i, r in enumerate(requests) if r.env_id == env_id]
        for i, result in zip(part, _rollout_env([requests[i] for i in part], env_id)):
            out[i] = result
    return out


def _starts(counts: np.ndarray) -> np.ndarray:
    """Where each of consecutive blocks of `counts` entries starts: `[0, c0, c0 + c1, ...]` (k,)."""
    return np.cumsum(counts) - counts


def _rollout_env(requests: list[RolloutRequest], env_id: str) -> list[tuple[Rollouts, np.ndarray]]:
    """`rollout_many` for requests of one env."""
    for request in requests:
        _check_episodes(env_id, request.n_episodes)
        if not len(request.trees):
            raise ValueError("rollout_trees needs at least one tree, got an empty sequence")
        for k, tree in enumerate(request.trees):
            try:
                _validated(tree, env_id)
            except ValueError as error:
                raise ValueError(f"tree {k} is not a valid {env_id} policy: {error}") from None
    sizes = np.array([len(r.trees) for r in requests])
    table = compile_trees([tree for r in requests for tree in r.trees])
    # Request p's trees are the table's trees offset[p] .. offset[p] + sizes[p] - 1.
    offset = _starts(sizes)
    owner = np.repeat(np.arange(len(requests)), sizes)  # the request of each tree of the table
    local = np.arange(len(owner)) - offset[owner]  # its index there
    episodes = np.array([r.n_episodes for r in requests])[owner]
    # Rows of the deepest trees first: acting then descends only their rows below shallower depths.
    # The sort is stable, so each request's rows keep the order its own call gives them.
    order = np.argsort(-table.depths, kind="stable")
    counts = episodes[order]
    tree_index = np.repeat(order, counts)
    episode = np.arange(counts.sum()) - np.repeat(_starts(counts), counts)  # within its tree
    first = np.array([r.seed + r.first_episode for r in requests])
    seeds = first[owner[tree_index]] + episode
    row_of = np.empty(len(seeds), dtype=np.int64)  # row_of[start[k] + e]: the row of table tree k's episode e
    start = _starts(episodes)
    row_of[start[tree_index] + episode] = np.arange(len(seeds))
    cancel = np.zeros(len(seeds), dtype=bool)
    row_watch = None
    if any(r.watch is not None for r in requests):

        def row_watch(rows: np.ndarray, returns: np.ndarray) -> bool:
            changed = False
            trees, owners = tree_index[rows], owner[tree_index[rows]]
            for p in np.unique(owners):
                watch, mine = requests[p].watch, owners == p
                if watch is None:
                    continue
                stop = watch(local[trees[mine]], episode[rows[mine]], returns[mine])
                if stop is None or not len(stop):
                    continue
                stop = np.asarray(stop, dtype=np.int64)
                n = requests[p].n_episodes
                k = offset[p] + stop // n  # the table trees the request named
                cancel[row_of[start[k] + stop % n]] = True
                changed = True
            return changed

    obs_dim = env_info(env_id).obs_dim
    merged, _ = chunked_rows(
        env_id, seeds, lambda rows: table.bind(tree_index[rows], obs_dim), False, row_watch, cancel
    )
    results = []
    for p, r in enumerate(requests):
        k = offset[p] + np.arange(sizes[p])
        rows = (start[k][:, None] + np.arange(r.n_episodes)).ravel()  # tree-major, as the request asked
        picked = {name: v[row_of[rows]] for name, v in merged.items()}
        results.append((_to_rollouts(picked, len(k), r.n_episodes), cancel[row_of[rows]].reshape(len(k), -1)))
    return results


def rollout_policy(
    policy: Policy, env_id: str, n_episodes: int, seed: int = 0, record_states: bool = False
) -> tuple[Rollouts, np.ndarray | None]:
    """Roll out a callable `policy(obs (n, obs_dim)) -> (n,)` actions, e.g. an oracle.

    Returns `(rollouts with m = 1, states)`; `states` `(k, obs_dim)` holds every observation the
    policy acted on in a live episode when `record_states` (episode 0's in time order, then
    episode 1's, ...; split them with `rollouts.lengths`), else `None`.
    """
    _check_episodes(env_id, n_episodes)
    if not callable(policy):
        raise ValueError(f"policy must be callable obs -> actions, got {type(policy).__name__}")
    seeds = seed + np.arange(n_episodes)
    merged, states = chunked_rows(
        env_id, seeds, checked_binder(lambda obs, rows: policy(obs), env_id), record_states
    )
    return _to_rollouts(merged, 1, n_episodes), states


def episode_returns(tree: Tree, env_id: str, n_episodes: int, seed: int = 0) -> np.ndarray:
    """Return the `(n_episodes,)` returns of `tree` on episodes seeded `seed, seed + 1, ...`."""
    return rollout_trees([tree], env_id, n_episodes, seed=seed).returns[0]
