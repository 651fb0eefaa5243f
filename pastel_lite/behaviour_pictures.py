"""Behaviour pictures: what a tree policy does in one episode, as numbers and as a small PNG.

PotholeWorld-v0 shows the road with the lane the tree picks and the car's path; CartPole-v1 the
pole angle and cart position against the limits that end an episode. Drawn on a bare Agg canvas
(no pyplot state) so the bytes are stable and a notebook's figures are not disturbed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from pastel_lite.tree_formats import ACTION_COLORS
from pastel_lite.trees import Tree, act

THETA_LIMIT = 12 * 2 * np.pi / 360
"""CartPole-v1 ends an episode when the pole leans past this angle (12 degrees, in radians)."""
X_LIMIT = 2.4
"""CartPole-v1 ends an episode when the cart leaves `[-X_LIMIT, X_LIMIT]`."""
FIGSIZE, DPI, FONT = (4.8, 2.4), 100, 8
"""Behaviour pictures: inches, dots per inch and the smallest font size in points."""


@dataclass(frozen=True)
class _Episode:
    """One episode of a tree: the arrays a behaviour picture draws."""

    obs: np.ndarray  # (T + 1, obs_dim) states, the start first
    actions: np.ndarray  # (T,) int
    rewards: np.ndarray  # (T,) float
    hits: np.ndarray  # (T,) bool, PotholeWorld: the step met a pothole (all False for CartPole)
    truncated: bool


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return int(seed)


@lru_cache(maxsize=512)
def _episode(tree: Tree, env_id: str, seed: int) -> _Episode:
    """Run one episode of `tree` in `env_id`'s single gymnasium env after `reset(seed=seed)`."""
    import gymnasium

    from pastel_lite import pothole

    env = gymnasium.make(env_id)
    obs, _ = env.reset(seed=seed)
    states, actions, rewards, hits = [obs], [], [], []
    lane_rewards = pothole.lane_rewards(env.unwrapped.lam) if env_id == pothole.POTHOLE else None
    terminated = truncated = False
    while not (terminated or truncated):
        action = int(act(tree, obs[None, :])[0])
        obs, reward, terminated, truncated, _ = env.step(action)
        states.append(obs)
        actions.append(action)
        rewards.append(reward)
        hits.append(lane_rewards is not None and reward < lane_rewards[action] - 1e-9)
    env.close()
    return _Episode(
        np.array(states, dtype=float),
        np.array(actions, dtype=np.int64),
        np.array(rewards, dtype=float),
        np.array(hits, dtype=bool),
        bool(truncated),
    )


def _checked_episode(tree: Tree, env_id: str, seed: int) -> _Episode:
    from pastel_lite.trees import validate

    validate(tree, env_id)  # unknown env ids and invalid trees raise ValueError here
    return _episode(tree, env_id, _check_seed(seed))


def _cartpole_end(episode: _Episode) -> str:
    """Why a CartPole episode ended: "balanced", "pole angle" or "cart position"."""
    if episode.truncated:
        return "balanced"
    x, theta = episode.obs[-1, 0], episode.obs[-1, 2]
    # The env tests its float64 state; the float32 observation may sit a rounding error inside the
    # limit, so name the variable that went furthest past (or nearest to) its limit.
    return "pole angle" if abs(theta) / THETA_LIMIT >= abs(x) / X_LIMIT else "cart position"


def _potholes_met(episode: _Episode) -> set[tuple[int, float, float]]:
    """The `(lane, start, end)` potholes whose interval a hitting step's segment `[x_t, x_t+1]` met."""
    from pastel_lite.pothole import POTHOLES

    met = set()
    for t in np.flatnonzero(episode.hits):
        lane, x0, x1 = int(episode.actions[t]), episode.obs[t, 0], episode.obs[t + 1, 0]
        slack = 1e-4  # the positions are float32 observations; the env tested its float64 ones
        met |= {
            (lane, start, end) for start, end in POTHOLES[lane] if x0 - slack <= end and x1 + slack >= start
        }
    return met


def behaviour_summary(tree: Tree, env_id: str, seed: int = 0) -> dict[str, Any]:
    """Return the numbers a behaviour picture states about `tree`'s episode seeded `seed`.

    Both envs: `steps` and `return`. PotholeWorld-v0: `hits` (steps that met a pothole, each
    costing the penalty), `potholes` (distinct potholes met) and `lane_changes` (steps whose lane
    differs from the step before).
    CartPole-v1: `ended`, one of "balanced" (lasted to the time limit), "pole angle", "cart position".
    """
    episode = _checked_episode(tree, env_id, seed)
    out: dict[str, Any] = {"steps": len(episode.actions), "return": float(episode.rewards.sum())}
    if env_id == "CartPole-v1":
        out["ended"] = _cartpole_end(episode)
    else:
        out["hits"] = int(episode.hits.sum())
        out["potholes"] = len(_potholes_met(episode))
        out["lane_changes"] = int(np.count_nonzero(np.diff(episode.actions)))
    return out


def _figure(left: float = 0.13, bottom: float = 0.17, top: float = 0.89) -> Any:
    """A figure on its own Agg canvas (no pyplot state), with fixed margins (a layout engine
    would double the drawing time)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=left, right=0.98, bottom=bottom, top=top)
    return fig


def _png(fig: Any) -> bytes:
    import io

    buffer = io.BytesIO()
    fig.canvas.print_png(buffer, metadata={"Software": None})  # no version string: stable bytes
    return buffer.getvalue()


def _draw_road(tree: Tree, episode: _Episode, summary: dict[str, Any]) -> Any:
    """The road: potholes dark, the lane the tree picks at each x shaded, the episode's path on top."""
    from pastel_lite import pothole

    fig = _figure()
    ax = fig.add_subplot()
    ax.set_facecolor("#9a9a9a")
    grid = np.linspace(0.0, pothole.LENGTH, 1001)
    lanes = act(tree, grid[:, None])
    cuts = np.r_[0, np.flatnonzero(np.diff(lanes)) + 1, len(grid) - 1]
    for lo, hi in zip(cuts[:-1], cuts[1:]):  # one shaded run per stretch of equal lanes
        lane = int(lanes[lo])
        ax.axhspan(
            lane - 0.5,
            lane + 0.5,
            xmin=grid[lo] / pothole.LENGTH,
            xmax=grid[hi] / pothole.LENGTH,
            color=ACTION_COLORS[lane % len(ACTION_COLORS)],
            alpha=0.55,
            lw=0,
        )
    for lane, holes in enumerate(pothole.POTHOLES):
        ax.broken_barh([(s, e - s) for s, e in holes], (lane - 0.3, 0.6), color="#303030", zorder=2)
    for y in (0.5, 1.5):
        ax.axhline(y, color="white", lw=0.8, ls=(0, (4, 4)), zorder=1)
    x, lane = episode.obs[:, 0], episode.actions
    path_x = np.repeat(x, 2)[1:-1]  # each step drives [x_t, x_t+1] in lane a_t
    path_y = np.repeat(lane, 2)
    ax.plot(path_x, path_y, color="#c01818", lw=1.4, zorder=3)
    ax.plot(x[:-1], lane, "o", color="#c01818", ms=2, zorder=3)
    hit = np.flatnonzero(episode.hits)
    ax.plot((x[hit] + x[hit + 1]) / 2, lane[hit], "x", color="red", ms=7, mew=2, zorder=4)
    ax.set_xlim(0, pothole.LENGTH)
    ax.set_ylim(2.5, -0.5)  # lane 0 (fast) on top, as in the env's picture
    ax.set_yticks([0, 1, 2], ["lane 0", "lane 1", "lane 2"], fontsize=FONT)
    ax.tick_params(axis="x", labelsize=FONT)
    ax.set_xlabel("x (road position)", fontsize=FONT)
    hits, holes, changes = summary["hits"], summary["potholes"], summary["lane_changes"]
    ax.set_title(
        f"{hits} hit{'s' * (hits != 1)} on {holes} pothole{'s' * (holes != 1)}, "
        f"{changes} lane change{'s' * (changes != 1)}, return {summary['return']:.1f} "
        f"(seed {summary['seed']})",
        fontsize=FONT + 1,
    )
    return fig


def _draw_cartpole(episode: _Episode, summary: dict[str, Any]) -> Any:
    """Pole angle and cart position over the episode, against the limits that end it."""
    fig = _figure()
    axes = fig.subplots(2, 1, sharex=True)
    t = np.arange(len(episode.obs))
    rows = (
        (np.degrees(episode.obs[:, 2]), np.degrees(THETA_LIMIT), "angle (°)"),
        (episode.obs[:, 0], X_LIMIT, "cart x"),
    )
    for ax, (values, limit, label) in zip(axes, rows):
        ax.axhspan(-limit, limit, color="#e8f4e8", lw=0)
        ax.axhline(limit, color="#c01818", lw=0.8, ls="--")
        ax.axhline(-limit, color="#c01818", lw=0.8, ls="--")
        ax.plot(t, values, color="#0072B2", lw=1.2)
        ax.set_ylim(-1.25 * limit, 1.25 * limit)
        ax.set_yticks([-limit, 0, limit], [f"{-limit:g}", "0", f"{limit:g}"])  # the limits, and few ticks
        ax.set_ylabel(label, fontsize=FONT)
        ax.tick_params(labelsize=FONT)
    axes[1].set_xlim(0, max(len(t) - 1, 1))
    axes[1].set_xlabel("step", fontsize=FONT)
    steps = summary["steps"]
    title = (
        f"balanced {steps}/{steps} steps"
        if summary["ended"] == "balanced"
        else f"fell after {steps} steps: {summary['ended']}"
    )
    axes[0].set_title(f"{title} (seed {summary['seed']})", fontsize=FONT + 1)
    return fig


def behaviour_figure(tree: Tree, env_id: str, seed: int = 0) -> Any:
    """Return the matplotlib `Figure` (on an Agg canvas, outside pyplot) that `behaviour_png` saves."""
    episode = _checked_episode(tree, env_id, seed)
    summary = behaviour_summary(tree, env_id, seed) | {"seed": int(seed)}
    if env_id == "CartPole-v1":
        return _draw_cartpole(episode, summary)
    return _draw_road(tree, episode, summary)


@lru_cache(maxsize=512)
def _behaviour_png(tree: Tree, env_id: str, seed: int) -> bytes:
    return _png(behaviour_figure(tree, env_id, seed))


def behaviour_png(tree: Tree, env_id: str, seed: int = 0) -> bytes:
    """Return a PNG (480 x 240 px) of what `tree` does in one episode of `env_id` seeded `seed`.

    PotholeWorld-v0: the road, the lane the tree picks at each `x` (shaded), the car's path in
    the episode, its pothole hits (red X) and lane changes. CartPole-v1: pole angle and cart
    position over time against the limits that end an episode, and how long it lasted. Cached
    per `(tree, env_id, seed)`; raises `ValueError` for an unknown env or an invalid tree.
    """
    _checked_episode(tree, env_id, seed)
    return _behaviour_png(tree, env_id, int(seed))
