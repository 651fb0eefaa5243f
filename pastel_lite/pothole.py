"""PotholeWorld-v0: a three-lane road with potholes, its vector env, and its exact optimum.

Our reconstruction of Topin et al. (2021); see `PotholeWorldEnv` for the spec. One pure step
function, `pothole_step`, drives both the single and the vector env; `value_iteration` solves
the known dynamics on a fine grid of `x`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.lib.stride_tricks import sliding_window_view

from pastel_lite.envs import POTHOLE
from pastel_lite.trees import Leaf, Split, Tree

LENGTH = 50.0
LAMBDA = 0.25
PENALTY = 0.8
"""Default penalty per hit. A lane-2 detour costs `2 lam` per step against 0.8 per hit, so raising
`lam` above ~0.37 makes it not worth it while lane-1 detours still pay (tested)."""
U_LOW, U_HIGH = 0.5, 1.5
MAX_STEPS = 200
POTHOLES: tuple[tuple[tuple[float, float], ...], ...] = (
    ((6.0, 8.0), (15.0, 16.5), (24.0, 26.0), (33.0, 35.0), (42.0, 44.0)),  # lane 0: fast
    ((11.0, 13.0), (23.0, 27.0), (38.0, 40.0), (47.0, 48.0)),  # lane 1: blocks the 3rd detour
    ((3.0, 5.0), (17.0, 20.0), (30.0, 32.0), (44.0, 46.0)),  # lane 2: slow
)
"""Closed pothole intervals `[start, end]` along the road, per lane."""


def lane_rewards(lam: float = LAMBDA) -> np.ndarray:
    """Return the `(3,)` per-step reward of each lane, `(1, 1 - lam, 1 - 2 lam)`."""
    return 1.0 - lam * np.arange(3.0)


def _pothole_arrays(potholes: Sequence[Sequence[tuple[float, float]]]) -> np.ndarray:
    """Return `(3, k, 2)` interval bounds, padded with empty intervals `(inf, -inf)`."""
    k = max(len(lane) for lane in potholes)
    out = np.tile([np.inf, -np.inf], (len(potholes), k, 1))
    for a, lane in enumerate(potholes):
        out[a, : len(lane)] = np.asarray(lane, dtype=float).reshape(-1, 2)
    return out


def pothole_step(
    x: np.ndarray,
    action: np.ndarray,
    u: np.ndarray,
    lam: float = LAMBDA,
    penalty: float = PENALTY,
    potholes: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return `(x_next, reward, terminated)`, each `(n,)`, for positions `x`, lanes and moves `u`.

    A step hits when the closed segment `[x, x + u]` meets a pothole of the chosen lane;
    `x_next` is clipped to the road length.
    """
    holes = _pothole_arrays(POTHOLES) if potholes is None else potholes
    x, action, u = np.asarray(x, float), np.asarray(action, np.int64), np.asarray(u, float)
    lane = holes[action]  # (n, k, 2)
    x_end = x + u
    hit = ((x[:, None] <= lane[..., 1]) & (x_end[:, None] >= lane[..., 0])).any(axis=1)
    reward = lane_rewards(lam)[action] - penalty * hit
    return np.minimum(x_end, LENGTH), reward, x_end >= LENGTH


def hit_probability(x: np.ndarray, potholes: np.ndarray | None = None) -> np.ndarray:
    """Return `(n, 3)`: the chance a step from each `x` (shape `(n,)`) hits a pothole, per lane.

    Exact under `u ~ U(U_LOW, U_HIGH)`: the step hits the first pothole ending at or after `x`
    iff `x + u` reaches its start.
    """
    holes = _pothole_arrays(POTHOLES) if potholes is None else potholes
    x = np.asarray(x, float)[:, None, None]
    reach = np.clip((x + U_HIGH - holes[..., 0]) / (U_HIGH - U_LOW), 0.0, 1.0)
    return np.where(x <= holes[..., 1], reach, 0.0).max(axis=-1)


# --- exact optimum on a grid -----------------------------------------------------------------


def _backward(
    immediate: np.ndarray, dx: float, choose: Callable[[np.ndarray, slice], np.ndarray], batch: int
) -> tuple[np.ndarray, np.ndarray]:
    """Return `(q (batch, G, 3), v (batch, G))` by one backward sweep over the grid.

    `immediate` `(G, 3)` is the expected one-step reward; the next position is integrated by the
    trapezoid rule over `u` on the same grid. Every step moves at least `U_LOW`, so blocks of
    `U_LOW / dx` points only need values already computed.
    """
    size = len(immediate)
    k_lo, k_hi = round(U_LOW / dx), round(U_HIGH / dx)
    weights = np.ones(k_hi - k_lo + 1)
    weights[[0, -1]] = 0.5
    weights /= weights.sum()
    v = np.zeros((batch, size + k_hi))  # x >= LENGTH is terminal: value 0
    q = np.tile(immediate, (batch, 1, 1))
    q[:, -1] = 0.0  # x = LENGTH is terminal
    for end in range(size - 1, 0, -k_lo):
        block = slice(max(0, end - k_lo), end)
        ahead = v[:, block.start + k_lo : end - 1 + k_hi + 1]
        future = sliding_window_view(ahead, len(weights), axis=-1) @ weights
        q[:, block] += future[..., None]
        v[:, block] = choose(q[:, block], block)
    return q, v[:, :size]


def _immediate(x: np.ndarray, lam: float, penalty: float) -> np.ndarray:
    return lane_rewards(lam) - penalty * hit_probability(x)


@dataclass(frozen=True)
class PotholeSolution:
    """Optimal (or worst) Q-values of PotholeWorld on the grid `x`."""

    x: np.ndarray  # (G,) grid from 0 to LENGTH
    q: np.ndarray  # (G, 3)
    v: np.ndarray  # (G,) max (or min) over lanes of q
    lam: float

    @property
    def start_value(self) -> float:
        """Expected return from the start `x = 0`."""
        return float(self.v[0])

    def q_at(self, obs: np.ndarray) -> np.ndarray:
        """Return `(n, 3)` Q-values at observations `obs` of shape `(n, 1)` (nearest grid point)."""
        x = np.asarray(obs, float).reshape(len(obs), -1)[:, 0]
        dx = self.x[1] - self.x[0]
        return self.q[np.clip(np.rint(x / dx).astype(np.int64), 0, len(self.x) - 1)]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n,)` greedy lanes at observations `obs` of shape `(n, 1)`."""
        return self.q_at(obs).argmax(axis=1)


def value_iteration(
    lam: float = LAMBDA, dx: float = 0.01, penalty: float = PENALTY, worst: bool = False
) -> PotholeSolution:
    """Return the exact-dynamics optimum on a grid of step `dx` (`worst=True`: the minimum)."""
    if not 0 < dx <= U_LOW / 2 or abs(U_LOW / dx - round(U_LOW / dx)) > 1e-9:
        raise ValueError(f"dx must divide {U_LOW} and be at most {U_LOW / 2}, got {dx}")
    x = np.linspace(0.0, LENGTH, round(LENGTH / dx) + 1)
    pick = np.min if worst else np.max
    q, v = _backward(_immediate(x, lam, penalty), dx, lambda q, _: pick(q, axis=-1), batch=1)
    return PotholeSolution(x=x, q=q[0], v=v[0], lam=lam)


def expected_returns(
    policies: Sequence[Callable[[np.ndarray], np.ndarray]],
    lam: float = LAMBDA,
    dx: float = 0.01,
    penalty: float = PENALTY,
) -> np.ndarray:
    """Return `(k,)` exact expected returns from `x = 0` of policies `obs (n, 1) -> (n,)` lanes."""
    x = np.linspace(0.0, LENGTH, round(LENGTH / dx) + 1)
    obs = x[:, None].astype(np.float32)
    lanes = np.stack([np.asarray(p(obs), dtype=np.int64) for p in policies])  # (k, G)

    def follow(q: np.ndarray, block: slice) -> np.ndarray:
        return np.take_along_axis(q, lanes[:, block, None], axis=-1)[..., 0]

    _, v = _backward(_immediate(x, lam, penalty), dx, follow, batch=len(lanes))
    return v[:, 0]


RETURN_TOP: float = value_iteration().start_value
"""The optimum's expected return from `x = 0` (about 45.7): a return feature of 1."""
RETURN_BOTTOM: float = value_iteration(worst=True).start_value
"""The worst policy's expected return (about 5.6), a bound below every policy: a feature of 0."""


def oracle_tree(solution: PotholeSolution | None = None) -> Tree:
    """Return the greedy policy of `solution` (default: the optimum) as a balanced tree on `x`.

    Each run of equal lanes on the grid becomes one leaf; a policy with `k` runs gives a tree of
    depth `ceil(log2 k)`.
    """
    sol = value_iteration() if solution is None else solution
    lanes = sol.act(sol.x[:, None])
    cut = np.flatnonzero(np.diff(lanes))
    thresholds = np.round((sol.x[cut] + sol.x[cut + 1]) / 2, 6)
    actions = [int(lanes[0]), *(int(lanes[i + 1]) for i in cut)]

    def build(lo: int, hi: int) -> Tree:
        if hi - lo == 1:
            return Leaf(actions[lo])
        mid = (lo + hi) // 2
        return Split(0, float(thresholds[mid - 1]), build(lo, mid), build(mid, hi))

    return build(0, len(actions))


# --- environments ----------------------------------------------------------------------------

ROAD_W, LANE_H, MARGIN = 600, 40, 10


def render_road(x: float, lane: int, potholes: np.ndarray | None = None) -> np.ndarray:
    """Return an `(H, W, 3)` uint8 picture: lane 0 on top, potholes dark, the car red at `x`."""
    holes = _pothole_arrays(POTHOLES) if potholes is None else potholes
    scale = ROAD_W / LENGTH
    img = np.full((3 * LANE_H + 2 * MARGIN, ROAD_W, 3), (60, 140, 60), np.uint8)  # grass
    img[MARGIN : MARGIN + 3 * LANE_H] = (110, 110, 110)
    for a in range(3):
        top = MARGIN + a * LANE_H
        for start, end in holes[a][np.isfinite(holes[a, :, 0])]:
            img[top + 8 : top + LANE_H - 8, int(start * scale) : int(np.ceil(end * scale))] = 30
        if a:
            img[top : top + 2, (np.arange(ROAD_W) // 10) % 2 == 0] = 240  # dashed lane line
    left = int(np.clip(x * scale, 0, ROAD_W - 16))
    top = MARGIN + int(lane) * LANE_H + 12
    img[top : top + LANE_H - 24, left : left + 16] = (200, 30, 30)
    return img


class PotholeWorldEnv(gymnasium.Env):
    """Drive a car down a three-lane road, choosing a lane each step and dodging potholes.

    ## Observation
    | index | name | min | max | meaning |
    |---|---|---|---|---|
    | 0 | `x` | 0 | `LENGTH` = 50 | position along the road, `Box([0], [50])`, float32 |

    ## Actions
    `Discrete(3)`: the lane to drive in for this step (0 fast, 1 middle, 2 slow). The lane is not
    part of the state: every step picks one afresh.

    ## Transition and reward
    `x += u` with `u ~ Uniform(0.5, 1.5)` from `np_random`. Reward `lane_reward[a] -
    pothole_penalty * hit`, `lane_reward = (1, 1 - lam, 1 - 2 lam)`, `hit` when the segment
    `[x, x + u]` meets a pothole interval of lane `a` (`POTHOLES`; lane 0 has the most).

    ## Start
    `x = 0`.

    ## Episode end
    | kind | when |
    |---|---|
    | terminated | `x >= 50` |
    | truncated | after `max_episode_steps` = 200 steps (never reached: `u >= 0.5`) |

    ## Arguments
    | name | default | meaning |
    |---|---|---|
    | `lam` | 0.25 | lane trade-off: lane `a` pays `1 - a * lam` |
    | `pothole_penalty` | 0.8 | subtracted on a hit |
    | `potholes` | `POTHOLES` | per-lane tuples of `(start, end)` intervals |
    | `max_episode_steps` | 200 | truncation |
    | `render_mode` | `None` | `"rgb_array"` returns an `(140, 600, 3)` uint8 picture |
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        lam: float = LAMBDA,
        pothole_penalty: float = PENALTY,
        potholes: Sequence[Sequence[tuple[float, float]]] = POTHOLES,
        max_episode_steps: int = MAX_STEPS,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.lam, self.pothole_penalty = lam, pothole_penalty
        self.max_episode_steps = max_episode_steps
        self.holes = _pothole_arrays(potholes)
        self.observation_space = spaces.Box(0.0, LENGTH, shape=(1,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self._x, self._steps, self._lane = 0.0, 0, 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start at x = 0; `seed` seeds the moves of this and later episodes."""
        super().reset(seed=seed)
        self._x, self._steps, self._lane = 0.0, 0, 0
        return np.array([self._x], dtype=np.float32), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Drive one move `u ~ U(0.5, 1.5)` in lane `action`; return gymnasium's 5-tuple."""
        u = self.np_random.uniform(U_LOW, U_HIGH)
        x, reward, terminated = pothole_step(
            np.array([self._x]), np.array([action]), np.array([u]),
            self.lam, self.pothole_penalty, self.holes,
        )  # fmt: skip
        self._x, self._lane = float(x[0]), int(action)
        self._steps += 1
        truncated = self._steps >= self.max_episode_steps and not terminated[0]
        obs = np.array([self._x], dtype=np.float32)
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated), {}

    def render(self) -> np.ndarray | None:
        """Return the road, lanes, potholes and car as an (H, W, 3) uint8 array (`rgb_array`)."""
        if self.render_mode != "rgb_array":
            return None
        return render_road(self._x, self._lane, self.holes)


@lru_cache(maxsize=4096)
def _seeded_moves(seed: int, n_steps: int) -> np.ndarray:
    """Return the `(n_steps,)` moves `PotholeWorldEnv` makes after `reset(seed=seed)` (cached)."""
    moves = np.random.default_rng(seed).uniform(U_LOW, U_HIGH, n_steps)
    moves.setflags(write=False)
    return moves


class PotholeWorldVectorEnv(VectorEnv):
    """`num_envs` PotholeWorlds stepped together by `pothole_step`, with next-step autoreset.

    `reset(seed=s)` seeds `np_random`; `reset(options={"seeds": seeds})` makes row `r`'s first
    episode draw its moves from `np.random.default_rng(seeds[r])`, exactly the moves a single
    `PotholeWorldEnv` makes after `reset(seed=seeds[r])`. Later episodes draw from `np_random`.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        lam: float = LAMBDA,
        pothole_penalty: float = PENALTY,
        potholes: Sequence[Sequence[tuple[float, float]]] = POTHOLES,
        max_episode_steps: int = MAX_STEPS,
        render_mode: str | None = None,
    ):
        self.num_envs, self.render_mode = num_envs, render_mode
        self.lam, self.pothole_penalty = lam, pothole_penalty
        self.max_episode_steps = max_episode_steps
        self.holes = _pothole_arrays(potholes)
        self.single_observation_space = spaces.Box(0.0, LENGTH, shape=(1,), dtype=np.float32)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._x = np.zeros(num_envs)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._prev_done = np.zeros(num_envs, dtype=bool)
        self._seeded = np.zeros(num_envs, dtype=bool)
        self._moves = np.zeros((num_envs, 0))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Start every row at x = 0; `options={"seeds": (num_envs,)}` gives row r the moves of
        `PotholeWorldEnv.reset(seed=seeds[r])` for its first episode."""
        super().reset(seed=seed)
        self._x[:], self._steps[:], self._prev_done[:] = 0.0, 0, False
        seeds = (options or {}).get("seeds")
        self._seeded = np.full(self.num_envs, seeds is not None)
        if seeds is not None:
            seeds = np.asarray(seeds, dtype=np.int64)
            if seeds.shape != (self.num_envs,):
                raise ValueError(f"options['seeds'] needs {self.num_envs} seeds, got {seeds.shape}")
            unique, inverse = np.unique(seeds, return_inverse=True)
            moves = [_seeded_moves(int(s), self.max_episode_steps) for s in unique]
            self._moves = np.stack(moves)[inverse]
        return self._x[:, None].astype(np.float32), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step every row (next-step autoreset, like gymnasium's vector envs)."""
        u = self.np_random.uniform(U_LOW, U_HIGH, self.num_envs)
        seeded = np.flatnonzero(self._seeded)
        u[seeded] = self._moves[seeded, np.minimum(self._steps[seeded], self.max_episode_steps - 1)]
        x, reward, terminated = pothole_step(
            self._x, actions, u, self.lam, self.pothole_penalty, self.holes
        )
        self._steps += 1
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        restart = np.flatnonzero(self._prev_done)  # rows that ended last step start over now
        x[restart], reward[restart] = 0.0, 0.0
        terminated[restart], truncated[restart] = False, False
        self._steps[restart], self._seeded[restart] = 0, False
        self._x, self._prev_done = x, terminated | truncated
        return x[:, None].astype(np.float32), reward, terminated, truncated, {}


if POTHOLE not in gymnasium.registry:
    gymnasium.register(
        id=POTHOLE,
        entry_point="pastel_lite.pothole:PotholeWorldEnv",
        vector_entry_point="pastel_lite.pothole:PotholeWorldVectorEnv",
        max_episode_steps=MAX_STEPS,
    )
