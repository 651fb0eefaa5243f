"""Oracles: strong non-tree policies with Q-values, the teachers VIPER and subtree rebuilding imitate.

CartPole-v1: a linear state-feedback controller `a = 1[k . s > 0]` whose gains `k` come from the
discrete-time LQR of the cart-pole linearised about upright (gymnasium's constants, Euler step
`tau = 0.02`), and Q(s, a) by Monte-Carlo look-ahead: take `a`, then follow the controller for
`horizon` steps in gymnasium's own `CartPoleVectorEnv` (set to the states by `_cartpole_engine.at_states`;
CartPole is deterministic given the state),
counting the steps survived and adding, if still up, a terminal value: the margin to the failure box
in [0, 1]. Without that margin every state the controller visits has max_a Q = min_a Q (both actions
survive: 0 of 10,000 visited states differed at horizon 100), so VIPER's first fit would have
all-zero weights.
PotholeWorld-v0: Q from `pothole_solver.value_iteration()` on a grid of positions.

`preferred_actions` is the oracle of a preference instead of the return: the best action for a
theta where an env can solve for one (PotholeWorld), the labels of the EA's rebuilds toward it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Protocol

import numpy as np
import scipy.linalg

from pastel_lite import _cartpole_engine
from pastel_lite.envs import CARTPOLE, POTHOLE, env_info

CARTPOLE_HORIZON = 10
"""Look-ahead steps after the first action. Horizons 10, 30 and 100 all gave VIPER trees of depth
<= 4 returning >= 490; 10 is the cheapest and weights almost every visited state."""
_X_LIMIT, _THETA_LIMIT = 2.4, 12 * 2 * np.pi / 360


class Oracle(Protocol):
    """A policy with Q-values; `obs` is `(n, obs_dim)`."""

    env_id: str

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n,)` int actions for `obs` `(n, obs_dim)`."""
        ...

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n, n_actions)` Q-values for `obs` `(n, obs_dim)`."""
        ...


def cartpole_linearisation() -> tuple[np.ndarray, np.ndarray]:
    """Return `(A (4, 4), B (4, 1))`: gymnasium's cart-pole Euler step linearised about upright.

    `s' ~= A s + B f` for a force `f` in newtons (actions push with `f = -10` or `+10`).
    """
    g, m_cart, m_pole, half_length, tau = 9.8, 1.0, 0.1, 0.5, 0.02
    total = m_cart + m_pole
    den = half_length * (4 / 3 - m_pole / total)
    a = np.zeros((4, 4))
    b = np.zeros((4, 1))
    a[0, 1] = a[2, 3] = 1.0
    a[3, 2] = g / den
    a[1, 2] = -m_pole * half_length * a[3, 2] / total
    b[3, 0] = -1 / (total * den)
    b[1, 0] = 1 / total + m_pole * half_length / (total * total * den)
    return np.eye(4) + tau * a, tau * b


def cartpole_lqr_gains(state_cost: tuple[float, ...] = (1, 1, 1, 1), action_cost: float = 1.0) -> np.ndarray:
    """Return LQR gains `k` `(4,)`, scaled so `k[2] = 1`, for pushing right when `k . s > 0`.

    Solves the discrete Riccati equation of `cartpole_linearisation()` for the quadratic costs
    `diag(state_cost)` and `action_cost`; the bang-bang controller keeps the sign of `-K s`.
    """
    ad, bd = cartpole_linearisation()
    q, r = np.diag(np.asarray(state_cost, float)), np.array([[action_cost]])
    p = scipy.linalg.solve_discrete_are(ad, bd, q, r)
    k = -np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad).ravel()
    return k / k[2]


@dataclass(frozen=True, eq=False)
class CartPoleOracle:
    """The LQR bang-bang controller with Monte-Carlo look-ahead Q-values in [1, horizon + 2]."""

    gains: np.ndarray
    """(4,) gains `k` on the 4 CartPole observations (`OBS_NAMES`); push right (action 1) when `k . s > 0`."""
    horizon: int = CARTPOLE_HORIZON
    """Controller steps simulated after the first action."""
    env_id: str = CARTPOLE

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n,)` int actions for `obs` `(n, 4)`."""
        return (np.asarray(obs, float) @ self.gains > 0).astype(np.int64)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Return `(n, 2)` Q-values: steps survived taking `a`, then the controller, plus the margin.

        All `2n` look-aheads run in one `CartPoleVectorEnv`; rows are masked once they terminate.
        """
        obs = np.asarray(obs, float).reshape(-1, 4)
        n = len(obs)
        if n == 0:
            return np.zeros((0, 2))
        env = _cartpole_engine.at_states(np.repeat(obs, 2, axis=0))
        actions = np.tile(np.arange(2), n)
        alive = np.ones(2 * n, dtype=bool)
        survived = np.zeros(2 * n)
        for _ in range(self.horizon + 1):
            next_obs, _, terminated, _, _ = env.step(actions)
            survived += alive
            alive &= ~terminated
            actions = self.act(next_obs)
        x, _, theta, _ = _cartpole_engine.state_of(env)
        margin = 1 - np.maximum(np.abs(x) / _X_LIMIT, np.abs(theta) / _THETA_LIMIT)
        env.close()
        return (survived + alive * np.clip(margin, 0, 1)).reshape(n, 2)


@dataclass(frozen=True, eq=False)
class PotholeOracle:
    """The value-iteration optimum of PotholeWorld-v0, Q read from its grid."""

    solution: object
    """A `pothole_solver.PotholeSolution` (`.q_at`, `.act`, `.start_value`)."""
    env_id: str = POTHOLE

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n,)` int lanes for positions `obs` `(n, 1)`."""
        return self.q_values(obs).argmax(axis=1)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Return the `(n, 3)` optimal Q-values for positions `obs` `(n, 1)`."""
        obs = np.asarray(obs, float).reshape(-1, 1)
        if len(obs) == 0:
            return np.zeros((0, 3))
        return np.asarray(self.solution.q_at(obs), dtype=float)


@cache
def get_oracle(env_id: str) -> Oracle:
    """Return the (cached) oracle of `env_id`; raise `ValueError` for an unknown id."""
    env_info(env_id)
    if env_id == CARTPOLE:
        return CartPoleOracle(gains=cartpole_lqr_gains())
    from pastel_lite.pothole_solver import value_iteration

    return PotholeOracle(solution=value_iteration())


def preferred_actions(env_id: str, thetas: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return `(actions (N, n), weights (N, n))`: the best action at `obs` `(n, obs_dim)` for each row of
    `thetas` `(N, d)`, and how much it matters there; PotholeWorld only (`pothole_solver.preferred_lanes`).

    Raises `ValueError` for an env with no solver for a preference (CartPole's cart focus and
    coverage are properties of a tree's splits, not sums over steps).
    """
    env_info(env_id)
    if env_id != POTHOLE:
        raise ValueError(
            f"{env_id} has no solver for a preference's best actions (only {POTHOLE} has one); "
            "keep EvolveConfig.theta_labels at 0 for it"
        )
    from pastel_lite.pothole_solver import preferred_lanes

    return preferred_lanes(thetas, obs)
