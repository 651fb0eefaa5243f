"""PotholeWorld-v0: a three-lane road with potholes, as a gymnasium env and a vector env.

Our reconstruction of Topin et al. (2021); see `PotholeWorldEnv` for the spec. The road, its
dynamics and picture live in `pothole_road`, the exact optimum in `pothole_solver`; both are
re-exported here, where notebooks and tests import them.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pastel_lite.envs import POTHOLE
from pastel_lite.pothole_road import (  # noqa: F401  (re-exported)
    LAMBDA,
    LANE_H,
    LENGTH,
    MARGIN,
    MAX_STEPS,
    PENALTY,
    POTHOLES,
    ROAD_W,
    U_HIGH,
    U_LOW,
    _pothole_arrays,
    hit_probability,
    lane_rewards,
    pothole_step,
    render_road,
)
from pastel_lite.pothole_solver import (  # noqa: F401  (re-exported)
    RETURN_BOTTOM,
    RETURN_TOP,
    PotholeSolution,
    expected_returns,
    oracle_tree,
    value_iteration,
)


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
        x, reward, terminated = pothole_step(self._x, actions, u, self.lam, self.pothole_penalty, self.holes)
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
