"""PotholeWorld's exact optimum: value iteration on a fine grid of `x`, exact expected returns of
any lane policy, and the optimum written as a tree.

Nothing is solved at import: `RETURN_TOP` / `RETURN_BOTTOM` are shipped constants (a test
recomputes them with `value_iteration`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from pastel_lite.pothole_road import LAMBDA, LENGTH, PENALTY, U_HIGH, U_LOW, hit_probability, lane_rewards
from pastel_lite.trees import Leaf, Split, Tree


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
    """Return the `(G, 3)` expected one-step reward of each lane at grid points `x`."""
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


RETURN_TOP: float = 45.71658867868575
"""The optimum's expected return from `x = 0`, `value_iteration().start_value`: a return feature of 1."""
RETURN_BOTTOM: float = 5.609038825674996
"""The worst policy's expected return, `value_iteration(worst=True).start_value`, a bound below every
policy: a return feature of 0."""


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
