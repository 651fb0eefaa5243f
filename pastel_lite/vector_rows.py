"""One episode per row of a numpy vector env: the step loops behind every rollout.

Row `r` starts from seed `seeds[r]`: CartPole rows from `np.random.default_rng(seeds[r]).uniform(
-0.05, 0.05, 4)`, the state `gymnasium.make("CartPole-v1").reset(seed=seeds[r])` draws; PotholeWorld
rows draw their moves from the same generator, as `PotholeWorldEnv.reset(seed=seeds[r])` does. An
ended row adds nothing (the vector envs autoreset it). Each loop must give, row by row, the episode
of the plain loop (one `gymnasium.make(env_id)` episode at a time, tests/test_rollout.py's
`gym_loop`), whatever the batch, chunking, compaction or pooling.

CartPole speed (docs/DECISIONS.md, "Rollout speed"): gymnasium's vector step has a fixed cost
whatever the batch, so the loop adds as little as it can per step: the policy is bound to the env slots once
per set of slots (`Binder`), lengths are written only on steps where some row ended (a row's return
is its length), and batches drop ended rows once a tenth of their rows have ended
(`COMPACT_BELOW`), so a few long episodes do not keep every short one stepping. The env handling
that touches gymnasium's internals (start states, pooling, compaction) is `_cartpole_engine`;
without it (an untested gymnasium) the same loop runs on gymnasium's plain sync vector env.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium
import numpy as np

import pastel_lite.pothole  # noqa: F401  (registers PotholeWorld-v0)
from pastel_lite import _cartpole_engine
from pastel_lite.envs import CARTPOLE, POTHOLE, env_info

__all__ = [
    "COMPACT_BELOW", "MAX_ROWS", "Binder", "Policy", "RowPolicy", "RowWatch", "checked_binder",
    "chunked_rows", "rollout_rows",
]  # fmt: skip

MAX_ROWS = 8192
"""Rows per vector env; bigger batches run in chunks (results do not depend on the chunking)."""

Policy = Callable[[np.ndarray], np.ndarray]
"""`policy(obs (n, obs_dim)) -> (n,)` actions."""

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
gymnasium's either way)."""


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
    if not alive.any():  # only rollout_trees_watched cancels, and it records no states
        return {"returns": lengths.astype(float), "lengths": lengths}, None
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
    return _rollout_bound(checked_binder(act, env_id), env_id, seeds, record_states)


def checked_binder(act: RowPolicy, env_id: str) -> Binder:
    """Return the `Binder` of a callable policy `act(obs, rows)`, its actions checked on every step.

    The envs' own per-step action check is lifted for compiled trees (checked once, when compiled;
    `_cartpole_engine`), so a callable policy's actions are checked here: `ValueError` unless it
    returns one int action in `0..n_actions - 1` per observation row.
    """
    n_actions = env_info(env_id).n_actions

    def checked(obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
        a, n = np.asarray(act(obs, rows), dtype=np.int64), len(obs)
        if a.shape != (n,) or (n and (a.min() < 0 or a.max() >= n_actions)):
            raise ValueError(
                f"a policy must return one action in 0..{n_actions - 1} per observation row ({n}), "
                f"got an array of shape {a.shape} with values in [{a.min() if a.size else '-'}, "
                f"{a.max() if a.size else '-'}]"
            )
        return a

    return lambda rows: lambda obs: checked(obs, rows)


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


def chunked_rows(
    env_id: str,
    seeds: np.ndarray,
    bind: Binder,
    record_states: bool,
    watch: RowWatch | None = None,
    cancel: np.ndarray | None = None,
) -> tuple[dict, np.ndarray | None]:
    """`rollout_rows` acting through `bind(rows)(obs)`, in chunks of `MAX_ROWS` rows (results do not
    depend on the chunking); returns the per-row arrays and the recorded states.

    With `watch`, `cancel` `(len(seeds),)` is the shared cancel mask (see `RowWatch`); each chunk
    sees its slice.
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
