"""Batched rollouts: every tree × episode is one row of a single numpy vector env.

Common random numbers: episode `i` (counting from `first_episode`) starts from seed `seed + i`
for every tree. CartPole rows start from `np.random.default_rng(seed + i).uniform(-0.05, 0.05,
4)`, the state `gymnasium.make("CartPole-v1").reset(seed=seed + i)` draws; PotholeWorld rows draw
their moves from the same generator, as `PotholeWorldEnv.reset(seed=seed + i)` does. An ended
row adds nothing (the vector envs autoreset it); CartPole batches drop ended rows once fewer than
half their rows are live, so a few long episodes do not keep every short one stepping.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Sequence

import gymnasium
import numpy as np

import pastel_lite.pothole  # noqa: F401  (registers PotholeWorld-v0)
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


@lru_cache(maxsize=1 << 16)
def _cartpole_start(seed: int) -> tuple[float, ...]:
    """Return the start state gymnasium's `CartPoleEnv.reset(seed=seed)` draws (cached)."""
    return tuple(np.random.default_rng(seed).uniform(-0.05, 0.05, 4))


def _cartpole_starts(seeds: np.ndarray) -> np.ndarray:
    """Return `(4, n)` start states, one generator per distinct seed (not per row)."""
    unique, inverse = np.unique(seeds, return_inverse=True)
    starts = np.array([_cartpole_start(int(s)) for s in unique])
    return starts[inverse].T.copy()


RowPolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""`act(obs (k, obs_dim), rows (k,)) -> (k,)` actions for the live rows `rows` of a batch."""

COMPACT_BELOW = 0.5
"""A CartPole batch moves its live rows into a smaller vector env once fewer than this share of
its rows are live, so ended episodes stop costing steps (the physics is gymnasium's either way)."""


def _start(env_id: str, seeds: np.ndarray) -> tuple[gymnasium.vector.VectorEnv, np.ndarray]:
    """Return a vector env with one row per seed, reset to the common-random-number starts."""
    env = gymnasium.make_vec(env_id, num_envs=len(seeds), vectorization_mode="vector_entry_point")
    if env_id == CARTPOLE:
        env.reset(seed=int(seeds[0]))
        env.unwrapped.state = _cartpole_starts(seeds)
        return env, env.unwrapped.state.T.astype(np.float32)
    obs, _ = env.reset(seed=int(seeds[0]), options={"seeds": seeds})
    return env, obs


def _compact_cartpole(
    env: gymnasium.vector.VectorEnv, keep: np.ndarray
) -> gymnasium.vector.VectorEnv:
    """Return a CartPole vector env holding only rows `keep` of `env`, mid-episode."""
    small = gymnasium.make_vec(CARTPOLE, num_envs=len(keep), vectorization_mode="vector_entry_point")
    small.reset(seed=0)
    old, new = env.unwrapped, small.unwrapped
    new.state = old.state[:, keep].copy()
    new.steps = old.steps[keep].copy()
    new.prev_done = old.prev_done[keep].copy()
    env.close()
    return small


def _totals(env_id: str, n: int) -> dict[str, np.ndarray]:
    """Zeroed per-row totals: returns and lengths, plus PotholeWorld's lane statistics."""
    totals = {"returns": np.zeros(n), "lengths": np.zeros(n, dtype=np.int64)}
    if env_id == POTHOLE:
        totals |= {"lane_changes": np.zeros(n, dtype=np.int64), "lane_distance": np.zeros((n, 3))}
    return totals


def _add_totals(out: dict[str, np.ndarray], acc: dict[str, np.ndarray], rows: np.ndarray) -> None:
    """Add the per-slot totals `acc` into `out` at the slots' original `rows`."""
    for key, value in acc.items():
        out[key][rows] += value


def rollout_rows(
    act: RowPolicy, env_id: str, seeds: np.ndarray, record_states: bool = False
) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """Roll out one episode per entry of `seeds` `(n,)`, row `r` acting through `act(obs, rows)`.

    Returns per-row arrays (`returns`, `lengths`, and for PotholeWorld `lane_changes`,
    `lane_distance`) and, when `record_states`, every observation acted on in a live episode,
    grouped by row (row 0's `lengths[0]` states in time order, then row 1's, ...).
    """
    seeds = np.asarray(seeds, dtype=np.int64)
    n = len(seeds)
    env, obs = _start(env_id, seeds)
    rows = np.arange(n)  # the original row of each env slot
    alive = np.ones(n, dtype=bool)
    out, acc = _totals(env_id, n), _totals(env_id, n)  # per original row; per env slot since the last compaction
    previous = np.full(n, -1)
    seen_obs, seen_rows = [], []
    while True:
        actions = np.asarray(act(obs, rows), dtype=np.int64)
        if record_states:
            seen_obs.append(obs[alive])
            seen_rows.append(rows[alive])
        next_obs, reward, terminated, truncated, _ = env.step(actions)
        # Masked whole-array updates: cheaper per step than indexing the live rows.
        np.add(acc["returns"], reward, out=acc["returns"], where=alive)
        acc["lengths"] += alive
        if env_id == POTHOLE:
            acc["lane_changes"] += alive & (previous >= 0) & (actions != previous)
            moved = np.where(alive, next_obs[:, 0] - obs[:, 0], 0.0)
            acc["lane_distance"][np.arange(len(actions)), actions] += moved
            previous = actions
        alive &= ~(terminated | truncated)
        n_alive = np.count_nonzero(alive)
        if n_alive == 0:
            break
        if env_id == CARTPOLE and n_alive < COMPACT_BELOW * len(alive):
            _add_totals(out, acc, rows)
            keep = np.flatnonzero(alive)
            env, rows, next_obs, alive = _compact_cartpole(env, keep), rows[keep], next_obs[keep], alive[keep]
            acc = _totals(env_id, n_alive)
        obs = next_obs
    _add_totals(out, acc, rows)
    env.close()
    if not record_states:
        return out, None
    all_rows = np.concatenate(seen_rows)
    order = np.argsort(all_rows, kind="stable")  # stable: time order within each row
    return out, np.concatenate(seen_obs)[order]


def _rollout(
    env_id: str, seeds: np.ndarray, act: RowPolicy, record_states: bool
) -> tuple[dict, np.ndarray | None]:
    """Run the rows in chunks of `MAX_ROWS` (results do not depend on the chunking)."""
    chunks = []
    for rows in np.array_split(np.arange(len(seeds)), -(-len(seeds) // MAX_ROWS)):
        chunks.append(rollout_rows(lambda obs, r, base=rows: act(obs, base[r]), env_id, seeds[rows], record_states))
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


def rollout_trees(
    trees: Sequence[Tree], env_id: str, n_episodes: int, seed: int = 0, first_episode: int = 0
) -> Rollouts:
    """Roll out every tree for episodes `first_episode .. first_episode + n_episodes - 1`.

    All `m × n_episodes` rows (tree-major) share one vector env and one compiled node table.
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
    tree_index = np.repeat(np.arange(len(trees)), n_episodes)
    seeds = np.tile(seed + first_episode + np.arange(n_episodes), len(trees))
    merged, _ = _rollout(env_id, seeds, lambda obs, rows: table.act(tree_index[rows], obs), False)
    return _to_rollouts(merged, len(trees), n_episodes)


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
    merged, states = _rollout(env_id, seeds, lambda obs, rows: policy(obs), record_states)
    return _to_rollouts(merged, 1, n_episodes), states


def episode_returns(tree: Tree, env_id: str, n_episodes: int, seed: int = 0) -> np.ndarray:
    """Return the `(n_episodes,)` returns of `tree` on episodes seeded `seed, seed + 1, ...`."""
    return rollout_trees([tree], env_id, n_episodes, seed=seed).returns[0]
