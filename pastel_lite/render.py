"""Draw tree policies and what they do: SVG trees, text rules, behaviour pictures.

The only module that touches graphviz or matplotlib for trees; the pictures are described by
the pure `tree_formats.to_dot` / `to_text`, so the names and colours come from one place. Trees
are laid out by Graphviz's `dot`, else by `graphviz-pure` (the same layout engine as a pip
package), else shown as coloured text rules (`tree_html`).
"""

from __future__ import annotations

import html
import shutil
import subprocess
import sys
import sysconfig
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Sequence, TextIO

import graphviz
import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.tree_formats import ACTION_COLORS, to_dot, to_text
from pastel_lite.trees import Tree, act, leaf_actions

DOT_MISSING = (
    "Trees cannot be drawn as SVG: neither Graphviz's `dot` program nor `graphviz-pure` was found. "
    "Install either one: `pip install graphviz-pure` (or `pip install \"pastel-lite[render]\"`, "
    "which brings it), or Graphviz itself with `sudo apt install graphviz` (Debian/Ubuntu), "
    "`brew install graphviz` (macOS) or `conda install graphviz`. "
    "Text rules (`print_tree`, `tree_html`) work without either."
)
PURE = "graphviz-pure"
"""The executable of the `graphviz-pure` pip package: Graphviz's layout as one program, `dot`'s flags."""


def _names(
    env_id: str | None, obs_names: Sequence[str] | None, action_names: Sequence[str] | None
) -> tuple[Sequence[str] | None, Sequence[str] | None]:
    if env_id is not None:
        info = env_info(env_id)
        obs_names = info.obs_names if obs_names is None else obs_names
        action_names = info.action_names if action_names is None else action_names
    return obs_names, action_names


def _script_dirs() -> list[str]:
    """Folders searched for `graphviz-pure` besides PATH: this Python's scripts folder, where pip
    puts it even when the environment is not activated (a kernel started by path)."""
    return [sysconfig.get_path("scripts")]


def _layout_program() -> str | None:
    """Return "dot" when Graphviz is on PATH, else the path of `graphviz-pure`, else None."""
    if shutil.which("dot"):
        return "dot"
    found = [shutil.which(PURE), *(shutil.which(PURE, path=folder) for folder in _script_dirs())]
    return next(filter(None, found), None)


@lru_cache(maxsize=1024)
def _svg_of_dot(dot: str) -> str:
    program = _layout_program()
    if program is None:
        raise RuntimeError(DOT_MISSING)
    try:
        if program == "dot":
            svg = graphviz.Source(dot).pipe(format="svg", encoding="utf-8")
        else:
            svg = subprocess.run([program, "-Tsvg"], input=dot, capture_output=True, text=True,
                                 encoding="utf-8", check=True, timeout=60).stdout
    except graphviz.ExecutableNotFound as e:
        raise RuntimeError(DOT_MISSING) from e
    except subprocess.CalledProcessError as e:
        raise RuntimeError(f"{program} could not draw the tree: {e.stderr.strip()[:500]}") from e
    except (OSError, subprocess.TimeoutExpired) as e:
        raise RuntimeError(f"{program} could not be run ({e}). {DOT_MISSING}") from e
    if "<svg" not in svg:
        raise RuntimeError(f"{program} returned no SVG; its output starts {svg[:80]!r}")
    return svg[svg.index("<svg"):]  # drop the XML prolog so the markup embeds in HTML


def tree_svg(
    tree: Tree,
    env_id: str | None = None,
    obs_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
) -> str:
    """Return SVG markup (starting at `<svg`) of `tree`, labelled with `env_id`'s names.

    Explicit `obs_names` / `action_names` override the env's. Laid out by `dot`, else by
    `graphviz-pure`; raises `RuntimeError` saying how to install either when both are missing.
    """
    return _svg_of_dot(to_dot(tree, *_names(env_id, obs_names, action_names)))


def svg_or_none(tree: Tree, env_id: str | None = None) -> str | None:
    """Return `tree_svg(tree, env_id)`, or None when Graphviz is missing (notebooks fall back to text)."""
    try:
        return tree_svg(tree, env_id)
    except RuntimeError:
        return None


def tree_text(tree: Tree, env_id: str | None = None) -> str:
    """Return the tree's text rules labelled with `env_id`'s observation and action names."""
    return to_text(tree, *_names(env_id, None, None))


def print_tree(tree: Tree, env_id: str | None = None, file: TextIO | None = None) -> None:
    """Print the tree's text rules (with `env_id`'s names) to `file` (default stdout)."""
    print(tree_text(tree, env_id), end="", file=file or sys.stdout)


TEXT_NOTICE = (
    "Shown as text rules: Graphviz is not installed. To draw trees, <code>pip install graphviz-pure</code> "
    "or install Graphviz (<code>apt install graphviz</code> / <code>brew install graphviz</code>)."
)


def text_html(tree: Tree, env_id: str | None = None, notice: str = TEXT_NOTICE) -> str:
    """Return the tree's text rules as HTML: a `<pre>` with each leaf's action in its colour,
    under a one-line `notice` (none if empty)."""
    actions = iter(leaf_actions(tree))  # to_text lists the leaves left to right, as leaf_actions does
    lines = []
    for line in tree_text(tree, env_id).splitlines():
        head, sep, name = line.partition("--- action: ")
        if sep:
            color = ACTION_COLORS[next(actions) % len(ACTION_COLORS)]
            line = (f'{html.escape(head + sep)}<span style="background:{color}; padding:0 0.3em">'
                    f"{html.escape(name)}</span>")
        else:
            line = html.escape(line)
        lines.append(line)
    rules = "\n".join(lines)
    note = f'<div style="font-size:85%; color:#555">{notice}</div>' if notice else ""
    return f'<div class="pastel-tree-text">{note}<pre style="text-align:left">{rules}</pre></div>'


def tree_html(tree: Tree, env_id: str | None = None) -> str:
    """Return HTML for `tree`: its SVG when Graphviz (`dot` or `graphviz-pure`) can draw it, else
    its text rules in colour with a one-line notice saying how to install Graphviz."""
    svg = svg_or_none(tree, env_id)
    return text_html(tree, env_id) if svg is None else svg


@dataclass(frozen=True)
class TreeView:
    """A tree with its env: drawn in notebooks (text rules if Graphviz is missing), rules when printed."""

    tree: Tree
    env_id: str | None = None

    def _repr_svg_(self) -> str | None:
        return svg_or_none(self.tree, self.env_id)

    def _repr_html_(self) -> str:
        return tree_html(self.tree, self.env_id)

    def __str__(self) -> str:
        return tree_text(self.tree, self.env_id)


def pair_html(
    tree_a: Tree, tree_b: Tree, env_id: str | None = None, titles: tuple[str, str] = ("A", "B")
) -> str:
    """Return HTML showing two trees side by side, each under its title (for widgets and notebooks).

    Each tree is `tree_html`: its SVG, or its text rules when Graphviz is missing.
    """
    cells = []
    for tree, title in zip((tree_a, tree_b), titles):
        cells.append(
            '<div style="flex:1; min-width:0; overflow:auto; text-align:center">'
            f"<h4>{html.escape(title)}</h4>{tree_html(tree, env_id)}</div>"
        )
    return f'<div style="display:flex; gap:2em; align-items:flex-start">{"".join(cells)}</div>'


@dataclass(frozen=True)
class PairView:
    """Two trees side by side in a notebook (`_repr_html_`); `.html` gives the markup."""

    tree_a: Tree
    tree_b: Tree
    env_id: str | None = None
    titles: tuple[str, str] = ("A", "B")

    @property
    def html(self) -> str:
        """The HTML markup of the pair."""
        return pair_html(self.tree_a, self.tree_b, self.env_id, self.titles)

    def _repr_html_(self) -> str:
        return self.html


def show_pair(
    tree_a: Tree, tree_b: Tree, env_id: str | None = None, titles: tuple[str, str] = ("A", "B")
) -> PairView:
    """Return a `PairView` that displays the two trees side by side in a notebook."""
    return PairView(tree_a, tree_b, env_id, titles)


def plot_action_strip(
    tree: Tree, env_id: str, low: float, high: float, ax: Any = None, resolution: int = 2000
) -> Any:
    """Draw the action a one-dimensional tree policy takes along `obs[0]` in `[low, high]`.

    For PotholeWorld this is the lane chosen at each road position. Returns the matplotlib axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    info = env_info(env_id)
    if info.obs_dim != 1:
        raise ValueError(f"plot_action_strip needs one observation variable; {env_id} has {info.obs_dim}")
    if not low < high:
        raise ValueError(f"need low < high, got low={low}, high={high}")
    ax = plt.subplots(figsize=(8, 0.8))[1] if ax is None else ax
    x = np.linspace(low, high, resolution)
    colors = ListedColormap([ACTION_COLORS[a % len(ACTION_COLORS)] for a in range(info.n_actions)])
    actions = act(tree, x[:, None])
    ax.imshow(actions[None, :], aspect="auto", cmap=colors, vmin=-0.5, vmax=info.n_actions - 0.5,
              extent=(low, high, 0, 1), interpolation="nearest")
    ax.set_yticks([])
    ax.set_xlabel(info.obs_names[0])
    handles = [Patch(color=colors(a), label=name) for a, name in enumerate(info.action_names)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    return ax


# --- behaviour pictures ----------------------------------------------------------------------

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
    return _Episode(np.array(states, dtype=float), np.array(actions, dtype=np.int64),
                    np.array(rewards, dtype=float), np.array(hits, dtype=bool), bool(truncated))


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
        met |= {(lane, start, end) for start, end in POTHOLES[lane]
                if x0 - slack <= end and x1 + slack >= start}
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
        ax.axhspan(lane - 0.5, lane + 0.5, xmin=grid[lo] / pothole.LENGTH, xmax=grid[hi] / pothole.LENGTH,
                   color=ACTION_COLORS[lane % len(ACTION_COLORS)], alpha=0.55, lw=0)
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
    ax.set_title(f"{hits} hit{'s' * (hits != 1)} on {holes} pothole{'s' * (holes != 1)}, "
                 f"{changes} lane change{'s' * (changes != 1)}, return {summary['return']:.1f} "
                 f"(seed {summary['seed']})", fontsize=FONT + 1)
    return fig


def _draw_cartpole(episode: _Episode, summary: dict[str, Any]) -> Any:
    """Pole angle and cart position over the episode, against the limits that end it."""
    fig = _figure()
    axes = fig.subplots(2, 1, sharex=True)
    t = np.arange(len(episode.obs))
    rows = ((np.degrees(episode.obs[:, 2]), np.degrees(THETA_LIMIT), "angle (°)"),
            (episode.obs[:, 0], X_LIMIT, "cart x"))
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
    title = (f"balanced {steps}/{steps} steps" if summary["ended"] == "balanced"
             else f"fell after {steps} steps: {summary['ended']}")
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
