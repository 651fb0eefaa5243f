"""Batched rollouts: every tree × episode is one row of a single numpy vector env.

Common random numbers: episode `i` (counting from `first_episode`) starts from seed `seed + i`
for every tree. CartPole rows start from `np.random.default_rng(seed + i).uniform(-0.05, 0.05,
4)`, the state `gymnasium.make("CartPole-v1").reset(seed=seed + i)` draws; PotholeWorld rows draw
their moves from the same generator, as `PotholeWorldEnv.reset(seed=seed + i)` does. An ended
row adds nothing (the vector envs autoreset it); CartPole batches drop ended rows once a tenth
of their rows have ended, so a few long episodes do not keep every short one stepping.

CartPole speed (see docs/DECISIONS.md, "Rollout speed"): gymnasium's vector step costs ~33 us
whatever the batch, so the loop adds as little as it can per step: the tree policy is bound to
the env slots once (`TreeTable.bind`), lengths are written only on steps where some row ended,
and vector envs are pooled instead of created for every batch and compaction. The env handling
that touches gymnasium's internals (start states, pooling, compaction) is `_cartpole_engine`;
without it (an untested gymnasium) the same loop runs on gymnasium's plain sync vector env.
`rollout_trees_watched` also reports each episode as it ends and stops the episodes its watch
names (the adaptive evaluator's speculative next round); the other rows are unaffected.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import gymnasium
import numpy as np

import pastel_lite.pothole  # noqa: F401  (registers PotholeWorld-v0)
from pastel_lite import _cartpole_engine
from pastel_lite.envs import CARTPOLE, POTHOLE, env_info
from pastel_lite.trees import Tree, compile_trees, validate

MAX_ROWS = 8192
"""Rows per vector env; bigger batches run in chunks (results do not depend on the chunking)."""

Policy = Callable[[np.ndarray], np.ndarray]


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


RowPolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""`act(obs (k, obs_dim), rows (k,)) -> (k,)` actions for the env slots holding original rows `rows`."""

Binder = Callable[[np.ndarray], Policy]
"""`bind(rows (k,)) -> policy(obs (k, obs_dim)) -> (k,)` actions for the env slots holding original
rows `rows`; a rollout binds once per set of slots (at the start and after each compaction)."""

RowWatch = Callable[[np.ndarray, np.ndarray], bool]
"""`watch(rows (k,), returns (k,)) -> changed`, called on each step where rows `rows` ended their
episode with `returns`; it may set entries of the rollout's `cancel` mask (one bool per row, shared
with the caller) and says whether it did. A cancelled live row stops at once: its `lengths` entry
is the steps it took, its other totals are partial."""

COMPACT_BELOW = 0.9
"""A CartPole batch moves its live rows into a smaller vector env (of `_size_class` rows) once
fewer than this share of its rows are live, so ended episodes stop costing steps (the physics is
gymnasium's either way). 0.9 from 0.5 once envs were pooled (a compaction then costs ~50 us):
one EA generation's rollouts 5-8% faster, 512 pole_angular_velocity-split episodes unchanged within noise."""


def _size_class(k: int) -> int:
    """Rows of the env a compaction to `k` live rows moves into: at least 32 (a step costs about
    the same below), else `k` rounded up to one of 8 sizes per octave, so sizes recur and pooled
    envs are reused; the padding rows (under a quarter of `k`) stay dead."""
    k = int(k)
    if k <= 32:
        return 32
    step = 1 << ((k - 1).bit_length() - 3)
    return -(-k // step) * step


def _start(env_id: str, seeds: np.ndarray) -> tuple[gymnasium.vector.VectorEnv, np.ndarray]:
    """Return a vector env with one row per seed, reset to the common-random-number starts."""
    if env_id == CARTPOLE:
        return _cartpole_engine.start(seeds)
    env = gymnasium.make_vec(env_id, num_envs=len(seeds), vectorization_mode="vector_entry_point")
    obs, _ = env.reset(seed=int(seeds[0]), options={"seeds": seeds})
    return env, obs


def _totals(env_id: str, n: int) -> dict[str, np.ndarray]:
    """Zeroed per-row totals: returns and lengths, plus PotholeWorld's lane statistics."""
    totals = {"returns": np.zeros(n), "lengths": np.zeros(n, dtype=np.int64)}
    if env_id == POTHOLE:
        totals |= {"lane_changes": np.zeros(n, dtype=np.int64), "lane_distance": np.zeros((n, 3))}
    return totals


def _grouped_states(seen_obs: list[np.ndarray], seen_rows: list[np.ndarray]) -> np.ndarray:
    """Concatenate the per-step live observations, grouped by row (time order within a row)."""
    order = np.argsort(np.concatenate(seen_rows), kind="stable")  # stable: time order within each row
    return np.concatenate(seen_obs)[order]


def _cartpole_rows(
    bind: Binder,
    seeds: np.ndarray,
    record_states: bool,
    watch: RowWatch | None = None,
    cancel: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """`rollout_rows` for CartPole: one pass over the rows per step only when some episode ended.

    CartPole-v1 pays 1 per live step, so a row's return is its length, and its length is the
    step on which it first reports `terminated | truncated` (all rows start at step 0). With
    `watch`, rows whose `cancel` entry it sets stop (see `RowWatch`).
    """
    n = len(seeds)
    rows = np.arange(n)  # the original row of each env slot
    alive = np.ones(n, dtype=bool) if cancel is None else ~cancel
    lengths = np.zeros(n, dtype=np.int64)
    if not alive.any():
        return {
            "returns": lengths.astype(float),
            "lengths": lengths,
        }, None  # only rollout_trees_watched cancels
    env, obs = _start(CARTPOLE, seeds)
    policy = bind(rows)
    seen_obs, seen_rows = [], []
    t = 0
    while True:
        actions = policy(obs)
        if record_states:
            seen_obs.append(obs[alive])
            seen_rows.append(rows[alive])
        obs, _, terminated, truncated, _ = env.step(actions)
        t += 1
        done = terminated | truncated
        if not np.count_nonzero(done):
            continue
        ended = done & alive  # ended rows autoreset and may end again: only the first end counts
        lengths[rows[ended]] = t
        alive &= ~done
        if (
            watch is not None
            and ended.any()
            and watch(rows[ended], np.full(np.count_nonzero(ended), float(t)))
        ):
            stopped = alive & cancel.take(rows)
            lengths[rows[stopped]] = t
            alive &= ~stopped
        n_alive = np.count_nonzero(alive)
        if n_alive == 0:
            break
        shrink = n_alive < COMPACT_BELOW * len(alive) and _size_class(n_alive) < len(alive)
        if shrink and _cartpole_engine.FAST:
            keep = np.flatnonzero(alive)
            slots = np.r_[keep, np.full(_size_class(n_alive) - n_alive, keep[0])]  # padded, dead
            env, rows, obs = _cartpole_engine.compact(env, slots), rows[slots], obs[slots]
            alive = np.arange(len(slots)) < n_alive
            policy = bind(rows)
    _cartpole_engine.release(env)
    out = {"returns": lengths.astype(float), "lengths": lengths}
    return out, _grouped_states(seen_obs, seen_rows) if record_states else None


def _pothole_rows(
    bind: Binder,
    seeds: np.ndarray,
    record_states: bool,
    watch: RowWatch | None = None,
    cancel: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """`rollout_rows` for PotholeWorld: masked whole-array totals (cheaper than indexing live rows)."""
    n = len(seeds)
    rows = np.arange(n)
    alive = np.ones(n, dtype=bool) if cancel is None else ~cancel
    acc = _totals(POTHOLE, n)
    if not alive.any():
        return acc, None  # only rollout_trees_watched cancels, and it records no states
    env, obs = _start(POTHOLE, seeds)
    policy = bind(rows)
    previous = np.full(n, -1)
    seen_obs, seen_rows = [], []
    while True:
        actions = policy(obs)
        if record_states:
            seen_obs.append(obs[alive])
            seen_rows.append(rows[alive])
        next_obs, reward, terminated, truncated, _ = env.step(actions)
        np.add(acc["returns"], reward, out=acc["returns"], where=alive)
        acc["lengths"] += alive
        acc["lane_changes"] += alive & (previous >= 0) & (actions != previous)
        moved = np.where(alive, next_obs[:, 0] - obs[:, 0], 0.0)
        acc["lane_distance"][np.arange(len(actions)), actions] += moved
        previous = actions
        ended = alive & (terminated | truncated)
        alive &= ~ended
        if watch is not None and ended.any() and watch(rows[ended], acc["returns"][ended]):
            alive &= ~cancel
        if not alive.any():
            break
        obs = next_obs
    env.close()
    return acc, _grouped_states(seen_obs, seen_rows) if record_states else None


def rollout_rows(
    act: RowPolicy, env_id: str, seeds: np.ndarray, record_states: bool = False
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """Roll out one episode per entry of `seeds` `(n,)`, row `r` acting through `act(obs, rows)`.

    Returns per-row arrays (`returns`, `lengths`, and for PotholeWorld `lane_changes`,
    `lane_distance`) and, when `record_states`, every observation acted on in a live episode,
    grouped by row (row 0's `lengths[0]` states in time order, then row 1's, ...).
    """
    return _rollout_bound(
        lambda rows: lambda obs: np.asarray(act(obs, rows), dtype=np.int64), env_id, seeds, record_states
    )


def _rollout_bound(
    bind: Binder,
    env_id: str,
    seeds: np.ndarray,
    record_states: bool = False,
    watch: RowWatch | None = None,
    cancel: np.ndarray | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """`rollout_rows` acting through `bind(rows)(obs)`, bound again only when the slots change."""
    seeds = np.asarray(seeds, dtype=np.int64)
    rows_of = _cartpole_rows if env_id == CARTPOLE else _pothole_rows
    return rows_of(bind, seeds, record_states, watch, cancel)


def _rollout(
    env_id: str,
    seeds: np.ndarray,
    bind: Binder,
    record_states: bool,
    watch: RowWatch | None = None,
    cancel: np.ndarray | None = None,
) -> tuple[dict, np.ndarray | None]:
    """Run the rows in chunks of `MAX_ROWS` (results do not depend on the chunking).

    With `watch`, `cancel` `(len(seeds),)` is the shared cancel mask; each chunk sees its slice.
    """
    chunks = []
    for rows in np.array_split(np.arange(len(seeds)), -(-len(seeds) // MAX_ROWS)):
        local_watch = local_cancel = None
        if watch is not None:
            local_cancel = cancel[rows[0] : rows[-1] + 1]  # a view: the watch's updates show through
            local_watch = lambda r, ret, base=rows: watch(base[r], ret)  # noqa: E731
        chunks.append(
            _rollout_bound(
                lambda r, base=rows: bind(base[r]),
                env_id,
                seeds[rows],
                record_states,
                local_watch,
                local_cancel,
            )
        )
    merged = {k: np.concatenate([c[0][k] for c in chunks]) for k in chunks[0][0]}
    states = np.concatenate([c[1] for c in chunks]) if record_states else None
    return merged, states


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
    _check_episodes(env_id, n_episodes)
    trees = list(trees)
    if not trees:
        raise ValueError("rollout_trees needs at least one tree, got an empty sequence")
    for k, tree in enumerate(trees):
        try:
            _validated(tree, env_id)
        except ValueError as error:
            raise ValueError(f"tree {k} is not a valid {env_id} policy: {error}") from None
    table = compile_trees(trees)
    # Rows of the deepest trees first: acting then descends only their rows below shallower depths.
    order = np.argsort(-table.depths, kind="stable")
    tree_index = np.repeat(order, n_episodes)
    seeds = np.tile(seed + first_episode + np.arange(n_episodes), len(trees))
    obs_dim = env_info(env_id).obs_dim
    position = np.argsort(order)  # position[k]: where tree k's rows start, in units of n_episodes
    cancel = np.zeros(len(seeds), dtype=bool)
    row_watch = None
    if watch is not None:

        def row_watch(rows: np.ndarray, returns: np.ndarray) -> bool:
            stop = watch(tree_index[rows], rows % n_episodes, returns)
            if stop is None or not len(stop):
                return False
            stop = np.asarray(stop, dtype=np.int64)
            cancel[position[stop // n_episodes] * n_episodes + stop % n_episodes] = True
            return True

    merged, _ = _rollout(
        env_id, seeds, lambda rows: table.bind(tree_index[rows], obs_dim), False, row_watch, cancel
    )
    stopped = cancel.reshape(len(trees), n_episodes)[position]
    return _to_rollouts(merged, len(trees), n_episodes).take(position), stopped  # row k is tree k again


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
    merged, states = _rollout(
        env_id, seeds, lambda rows: lambda obs: np.asarray(policy(obs), dtype=np.int64), record_states
    )
    return _to_rollouts(merged, 1, n_episodes), states


def episode_returns(tree: Tree, env_id: str, n_episodes: int, seed: int = 0) -> np.ndarray:
    """Return the `(n_episodes,)` returns of `tree` on episodes seeded `seed, seed + 1, ...`."""
    return rollout_trees([tree], env_id, n_episodes, seed=seed).returns[0]
