"""CartPole fast engine: gymnasium's `CartPoleVectorEnv` set to chosen states, pooled and compacted.

The plain path is gymnasium's public API: `gymnasium.make_vec(CARTPOLE, vectorization_mode="sync")`
reset with one seed per row (`reset(seed=[s0, s1, ...])`), each row a `CartPoleEnv`. The fast path
runs the same physics in one `CartPoleVectorEnv` but writes its private `state`, `steps` and
`prev_done` (for the common-random-number starts, for compaction and for the oracle's
look-aheads) and re-implements `CartPoleEnv.reset(seed=s)`'s draw,
`np.random.default_rng(s).uniform(-0.05, 0.05, 4)`; its envs also skip the per-step action check
(`_CheckedActions`: the actions were checked before). Those are gymnasium internals, checked for
gymnasium 1.x only: on another major version (or if the fields are missing) `FAST` is False and
every caller takes the plain path. tests/test_rollout.py checks that both paths give the same
episodes step by step.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from functools import lru_cache

import gymnasium
import numpy as np

from pastel_lite.envs import CARTPOLE

TESTED_MAJOR = 1
"""The gymnasium major version whose `CartPoleVectorEnv` internals the fast path writes."""


def _internals_present() -> bool:
    """True if gymnasium's `CartPoleVectorEnv` has the private fields the fast path writes."""
    try:
        from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

        env = CartPoleVectorEnv(num_envs=1)
        env.reset(seed=0)
        return all(hasattr(env, name) for name in ("state", "steps", "prev_done"))
    except Exception:  # noqa: BLE001 (any failure means: do not touch the internals)
        return False


FAST: bool = int(gymnasium.__version__.split(".")[0]) == TESTED_MAJOR and _internals_present()
"""Whether rollouts and oracles use the fast engine (else gymnasium's plain sync vector env)."""


@lru_cache(maxsize=1 << 16)
def _start_state(seed: int) -> tuple[float, ...]:
    """Return the start state gymnasium's `CartPoleEnv.reset(seed=seed)` draws (cached)."""
    return tuple(np.random.default_rng(seed).uniform(-0.05, 0.05, 4))


def start_states(seeds: np.ndarray) -> np.ndarray:
    """Return `(4, n)` start states, one generator per distinct seed (not per row)."""
    unique, inverse = np.unique(seeds, return_inverse=True)
    starts = np.array([_start_state(int(s)) for s in unique])
    return starts[inverse].T.copy()


_POOL: OrderedDict[int, list[gymnasium.vector.VectorEnv]] = OrderedDict()
_POOL_LOCK = threading.Lock()
POOL_SIZE = 64
"""Idle CartPole vector envs kept for reuse (creating one costs several of its steps)."""


class _CheckedActions(gymnasium.spaces.MultiDiscrete):
    """The action space of the fast engine's envs, whose `contains` passes every action.

    `CartPoleVectorEnv.step` asserts `action_space.contains(action)` on every step (about a fifth
    of a 500-row step). The actions the fast path passes come from trees whose every leaf was
    checked against the env's actions when they were compiled (`tree_validation`), or from an
    oracle of the env, so the per-step check can never fail; the physics is untouched.
    """

    def contains(self, x: object) -> bool:
        """True: the actions were checked before the rollout (see the class)."""
        return True


def _fresh(n: int) -> gymnasium.vector.VectorEnv:
    """Return a new `CartPoleVectorEnv` with `n` rows, reset, its per-step action check lifted."""
    env = gymnasium.make_vec(CARTPOLE, num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)  # seeds the autoreset of ended rows, whose states no result reads
    env.unwrapped.action_space = _CheckedActions(np.full(n, 2))
    return env


def _vector_env(n: int) -> gymnasium.vector.VectorEnv:
    """Return an idle `CartPoleVectorEnv` with `n` rows (the caller sets its state)."""
    with _POOL_LOCK:
        idle = _POOL.get(n)
        if idle:
            return idle.pop()
    return _fresh(n)


def release(env: gymnasium.vector.VectorEnv) -> None:
    """Give back an env from `start`/`compact`/`at_states` (pooled on the fast path, else closed)."""
    if not FAST:
        env.close()
        return
    with _POOL_LOCK:
        _POOL.setdefault(env.num_envs, []).append(env)
        _POOL.move_to_end(env.num_envs)
        while sum(map(len, _POOL.values())) > POOL_SIZE:
            _, idle = _POOL.popitem(last=False)
            for old in idle:
                old.close()


def _write(
    env: gymnasium.vector.VectorEnv, state: np.ndarray, steps: np.ndarray, prev_done: np.ndarray
) -> None:
    """Set a `CartPoleVectorEnv`'s private per-row state (the fast path's only writes)."""
    inner = env.unwrapped
    inner.state, inner.steps, inner.prev_done = state, steps, prev_done


def start(seeds: np.ndarray) -> tuple[gymnasium.vector.VectorEnv, np.ndarray]:
    """Return a vector env with one row per seed, row `r` where `CartPoleEnv.reset(seed=seeds[r])` starts,
    and its `(n, 4)` float32 observations."""
    seeds = np.asarray(seeds, dtype=np.int64)
    if not FAST:
        env = gymnasium.make_vec(CARTPOLE, num_envs=len(seeds), vectorization_mode="sync")
        obs, _ = env.reset(seed=[int(s) for s in seeds])
        return env, obs
    env = _vector_env(len(seeds))
    n = len(seeds)
    _write(env, start_states(seeds), np.zeros(n, dtype=np.int32), np.zeros(n, dtype=np.bool_))
    return env, env.unwrapped.state.T.astype(np.float32)


def compact(env: gymnasium.vector.VectorEnv, slots: np.ndarray) -> gymnasium.vector.VectorEnv:
    """Return a vector env whose row `i` continues row `slots[i]` of `env`, mid-episode (fast path only)."""
    if not FAST:
        raise RuntimeError("compaction needs the fast CartPole engine (gymnasium 1.x)")
    small = _vector_env(len(slots))
    old = env.unwrapped
    _write(small, old.state[:, slots], old.steps[slots], old.prev_done[slots])
    release(env)
    return small


def at_states(states: np.ndarray) -> gymnasium.vector.VectorEnv:
    """Return a fresh vector env whose row `r` is at state `states[r]` `(n, 4)`, step 0 of an episode."""
    states = np.asarray(states, dtype=float).reshape(-1, 4)
    n = len(states)
    if not FAST:
        env = gymnasium.make_vec(CARTPOLE, num_envs=n, vectorization_mode="sync")
        env.reset(seed=0)
        for sub, row in zip(env.envs, states):
            sub.unwrapped.state = row.copy()  # CartPoleEnv's documented-by-use public state
        return env
    env = _fresh(n)
    _write(env, states.T.copy(), np.zeros(n, dtype=np.int32), np.zeros(n, dtype=np.bool_))
    return env


def state_of(env: gymnasium.vector.VectorEnv) -> np.ndarray:
    """Return the `(4, n)` float64 physical state of every row (unrounded, unlike the observations)."""
    if not FAST:
        return np.array([sub.unwrapped.state for sub in env.envs], dtype=float).T
    return np.asarray(env.unwrapped.state)
