"""Batched rollouts: every tree × episode is one row of a single numpy vector env.

Common random numbers: episode `i` (counting from `first_episode`) starts from seed `seed + i`
for every tree. CartPole rows start from `np.random.default_rng(seed + i).uniform(-0.05, 0.05,
4)`, the state `gymnasium.make("CartPole-v1").reset(seed=seed + i)` draws; PotholeWorld rows draw
their moves from the same generator, as `PotholeWorldEnv.reset(seed=seed + i)` does. Rows keep
stepping after their episode ends (the vector envs autoreset), but an ended row adds nothing.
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


def _run(env_id: str, seeds: np.ndarray, policy: Policy, record_states: bool) -> dict:
    """Roll out `policy` on one row per entry of `seeds` `(n,)`; return per-row arrays."""
    n = len(seeds)
    env = gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    if env_id == CARTPOLE:
        env.reset(seed=int(seeds[0]))
        env.unwrapped.state = _cartpole_starts(seeds)
        obs = env.unwrapped.state.T.astype(np.float32)
    else:
        obs, _ = env.reset(seed=int(seeds[0]), options={"seeds": seeds})
    rows = np.arange(n)
    alive = np.ones(n, dtype=bool)
    out = {"returns": np.zeros(n), "lengths": np.zeros(n, dtype=np.int64)}
    if env_id == POTHOLE:
        out |= {"lane_changes": np.zeros(n, dtype=np.int64), "lane_distance": np.zeros((n, 3))}
        previous = np.full(n, -1)
    states = []
    while alive.any():
        actions = np.asarray(policy(obs), dtype=np.int64)
        if record_states:
            states.append(obs[alive])
        next_obs, reward, terminated, truncated, _ = env.step(actions)
        np.add(out["returns"], reward, out=out["returns"], where=alive)
        out["lengths"] += alive
        if env_id == POTHOLE:
            out["lane_changes"] += alive & (previous >= 0) & (actions != previous)
            out["lane_distance"][rows, actions] += np.where(alive, next_obs[:, 0] - obs[:, 0], 0.0)
            previous = actions
        alive &= ~(terminated | truncated)
        obs = next_obs
    env.close()
    out["states"] = np.concatenate(states) if record_states else None
    return out


def _rollout(
    env_id: str, seeds: np.ndarray, policy_rows: Callable[[np.ndarray], Policy], record_states: bool
) -> tuple[dict, np.ndarray | None]:
    """Run the rows in chunks of `MAX_ROWS`; `policy_rows(rows)` is the policy for those rows."""
    chunks = [
        _run(env_id, seeds[rows], policy_rows(rows), record_states)
        for rows in np.array_split(np.arange(len(seeds)), -(-len(seeds) // MAX_ROWS))
    ]
    keys = [k for k in chunks[0] if k != "states" and chunks[0][k] is not None]
    merged = {k: np.concatenate([c[k] for c in chunks]) for k in keys}
    states = np.concatenate([c["states"] for c in chunks]) if record_states else None
    return merged, states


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
            validate(tree, env_id)
        except ValueError as error:
            raise ValueError(f"tree {k} is not a valid {env_id} policy: {error}") from None
    table = compile_trees(trees)
    tree_index = np.repeat(np.arange(len(trees)), n_episodes)
    seeds = np.tile(seed + first_episode + np.arange(n_episodes), len(trees))
    merged, _ = _rollout(
        env_id, seeds, lambda rows: lambda obs: table.act(tree_index[rows], obs), False
    )
    return _to_rollouts(merged, len(trees), n_episodes)


def rollout_policy(
    policy: Policy, env_id: str, n_episodes: int, seed: int = 0, record_states: bool = False
) -> tuple[Rollouts, np.ndarray | None]:
    """Roll out a callable `policy(obs (n, obs_dim)) -> (n,)` actions, e.g. an oracle.

    Returns `(rollouts with m = 1, states)`; `states` `(k, obs_dim)` holds every observation the
    policy acted on in a live episode when `record_states`, else `None`.
    """
    _check_episodes(env_id, n_episodes)
    if not callable(policy):
        raise ValueError(f"policy must be callable obs -> actions, got {type(policy).__name__}")
    seeds = seed + np.arange(n_episodes)
    merged, states = _rollout(env_id, seeds, lambda rows: policy, record_states)
    return _to_rollouts(merged, 1, n_episodes), states


def episode_returns(tree: Tree, env_id: str, n_episodes: int, seed: int = 0) -> np.ndarray:
    """Return the `(n_episodes,)` returns of `tree` on episodes seeded `seed, seed + 1, ...`."""
    return rollout_trees([tree], env_id, n_episodes, seed=seed).returns[0]
