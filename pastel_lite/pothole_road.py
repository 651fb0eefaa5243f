"""PotholeWorld's road: the layout, the one-step dynamics, the hit chances, and its picture.

Our reconstruction of Topin et al. (2021). One pure step function, `pothole_step`, drives both
the single and the vector env (`pothole`); `pothole_solver` solves the same dynamics exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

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
