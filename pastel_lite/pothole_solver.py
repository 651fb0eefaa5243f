"""PotholeWorld's exact optimum: value iteration on a fine grid of `x`, exact expected returns of
any lane policy, and the optimum written as a tree.

Nothing is solved at import: `RETURN_TOP` / `RETURN_BOTTOM` are shipped constants (a test
recomputes them with `value_iteration`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from pastel_lite.pothole_road import LAMBDA, LENGTH, PENALTY, U_HIGH, U_LOW, hit_probability, lane_rewards
from pastel_lite.trees import Leaf, Split, Tree


def _backward(
    immediate: np.ndarray, dx: float, choose: Callable[[np.ndarray, slice], np.ndarray], batch: int
) -> tuple[np.ndarray, np.ndarray]:
    """Return `(q (batch, G, 3), v (batch, G))` by one backward sweep over the grid.

    `immediate` `(G, 3)` (or `(batch, G, 3)`, one per row) is the expected one-step reward; the
    next position is integrated by the trapezoid rule over `u` on the same grid. Every step moves
    at least `U_LOW`, so blocks of `U_LOW / dx` points only need values already computed.
    """
    size = immediate.shape[-2]
    k_lo, k_hi = round(U_LOW / dx), round(U_HIGH / dx)
    weights = np.ones(k_hi - k_lo + 1)
    weights[[0, -1]] = 0.5
    weights /= weights.sum()
    v = np.zeros((batch, size + k_hi))  # x >= LENGTH is terminal: value 0
    q = np.array(np.broadcast_to(immediate, (batch, size, 3)))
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


def expected_distance(x: np.ndarray) -> np.ndarray:
    """Return the expected distance of one step from each position `x`: `E[min(u, LENGTH - x)]`.

    >>> expected_distance(np.array([0.0, 49.0, 50.0]))
    array([1.   , 0.875, 0.   ])
    """
    rest = LENGTH - np.asarray(x, float)
    c = np.clip(rest, U_LOW, U_HIGH)  # u below c is taken whole, above it the road ends
    partial = ((c**2 - U_LOW**2) / 2 + rest * (U_HIGH - c)) / (U_HIGH - U_LOW)
    return np.where(rest >= U_HIGH, 1.0, np.where(rest <= U_LOW, rest, partial))


PREFERENCE_DX = 0.05
"""The grid step of `preferred_lanes`: labels for CART, so coarser than the optimum's 0.01."""
PREFERENCE_RATIOS = 200
"""`preferred_lanes` solves once for `PREFERENCE_RATIOS + 1` evenly spaced shares of the slow lane
in the two weights it uses, and reads each theta's lanes from the nearest."""


def preference_grid(dx: float = PREFERENCE_DX) -> np.ndarray:
    """Return the positions `preferred_lanes` solves on: 0 to `LENGTH` in steps of `dx`, the end included."""
    return np.linspace(0.0, LENGTH, round(LENGTH / dx) + 1)


def _step_rewards(thetas: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Return the `(N, G, 3)` expected one-step reward, at grid points `x`, of the per-step part of each
    row of `thetas` `(N, 4)` (see `preferred_lanes`)."""
    ret = _immediate(x, LAMBDA, PENALTY) / (RETURN_TOP - RETURN_BOTTOM)  # (G, 3)
    slow = np.array([0.0, 1.0, 1.0]) * (expected_distance(x) / LENGTH)[:, None]  # (G, 3)
    return thetas[:, 0, None, None] * ret + thetas[:, 3, None, None] * slow


def _solve_lanes(thetas: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Return `(lanes (N, G), gaps (N, G))` on the grid of step `dx` for each row of `thetas` `(N, 4)`."""
    x = preference_grid(dx)
    q, _ = _backward(_step_rewards(thetas, x), dx, lambda q, _: q.max(axis=-1), batch=len(thetas))
    return q.argmax(axis=-1), q.max(axis=-1) - q.min(axis=-1)


@cache
def _lane_table(ratios: int, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """`_solve_lanes` for the thetas `(1 - r, 0, 0, r)`, `r = k / ratios`, `k = 0 .. ratios` (read-only)."""
    r = np.linspace(0.0, 1.0, ratios + 1)
    lanes, gaps = _solve_lanes(np.stack([1 - r, 0 * r, 0 * r, r], axis=1), dx)
    lanes.flags.writeable = gaps.flags.writeable = False
    return lanes, gaps


def preferred_lanes(
    thetas: np.ndarray, obs: np.ndarray, dx: float = PREFERENCE_DX, ratios: int | None = PREFERENCE_RATIOS
) -> tuple[np.ndarray, np.ndarray]:
    """Return `(lanes (N, n), gaps (N, n))`: the best lane at positions `obs` `(n, 1)` for each row
    of `thetas` `(N, 4)`, and how much it matters there (the best minus the worst Q-value).

    The optimum of the part of `theta . features` that is a sum over steps. The return feature is
    the return rescaled by `RETURN_TOP - RETURN_BOTTOM`, and the slow-lane share is the distance
    driven in lanes 1 and 2 over `LENGTH`, so a step's reward is `theta[0] (r - penalty hit) /
    (RETURN_TOP - RETURN_BOTTOM) + theta[3] 1[lane > 0] E[distance] / LENGTH`. Simplicity and
    steadiness belong to the tree as a whole and get no weight here: the EA's selection weighs
    them (docs/DECISIONS.md, "Rebuilding toward the estimate's lanes").

    The lanes depend only on the slow lane's share `theta[3] / (theta[0] + theta[3])` of the two
    weights, and the gaps scale with their sum; for non-negative weights that share is rounded to
    the nearest of `ratios + 1` solved once (`ratios=None`, or a negative weight, solves each row).
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    if thetas.ndim != 2 or thetas.shape[1] != 4:
        raise ValueError(f"thetas must be (N, 4), one weight per PotholeWorld feature, got {thetas.shape}")
    x = np.asarray(obs, float).reshape(len(obs), -1)[:, 0]
    at = np.clip(np.rint(x / dx).astype(np.int64), 0, len(preference_grid(dx)) - 1)
    pair = thetas[:, [0, 3]]
    if ratios is None or (pair < 0).any():
        lanes, gaps = _solve_lanes(thetas, dx)
        return lanes[:, at], gaps[:, at]
    total = pair.sum(axis=1)
    share = np.divide(pair[:, 1], total, out=np.zeros(len(total)), where=total > 0)
    table_lanes, table_gaps = _lane_table(ratios, dx)
    k = np.rint(share * ratios).astype(np.int64)
    return table_lanes[k][:, at], total[:, None] * table_gaps[k][:, at]


def oracle_tree(solution: PotholeSolution | None = None) -> Tree:
    """Return the greedy policy of `solution` (default: the optimum) as a balanced tree on `x`.

    Each run of equal lanes on the grid becomes one leaf; a policy with `k` runs gives a tree of
    depth `ceil(log2 k)` (`lanes_tree`).
    """
    sol = value_iteration() if solution is None else solution
    return lanes_tree(sol.x, sol.act(sol.x[:, None]))


def lanes_tree(x: np.ndarray, lanes: np.ndarray) -> Tree:
    """Return the lanes `(G,)` chosen at increasing positions `x` `(G,)` as a balanced tree on `x`.

    Each run of equal lanes becomes one leaf, split from the next halfway between the two grid
    points; `k` runs give a tree of depth `ceil(log2 k)`.

    >>> lanes_tree(np.array([0.0, 1.0, 2.0]), np.array([1, 1, 2]))
    Split(0, 1.5, Leaf(1), Leaf(2))
    """
    x, lanes = np.asarray(x, float), np.asarray(lanes)
    cut = np.flatnonzero(np.diff(lanes))
    thresholds = np.round((x[cut] + x[cut + 1]) / 2, 6)
    actions = [int(lanes[0]), *(int(lanes[i + 1]) for i in cut)]

    def build(lo: int, hi: int) -> Tree:
        if hi - lo == 1:
            return Leaf(actions[lo])
        mid = (lo + hi) // 2
        return Split(0, float(thresholds[mid - 1]), build(lo, mid), build(mid, hi))

    return build(0, len(actions))
