"""Draw tree policies: Graphviz SVG for notebooks and widgets, text rules for terminals.

The only module that touches graphviz or matplotlib for trees; the pictures are described by
the pure `tree_formats.to_dot` / `to_text`, so the names and colours come from one place.
"""

from __future__ import annotations

import html
import sys
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Sequence, TextIO

import graphviz
import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.tree_formats import ACTION_COLORS, to_dot, to_text
from pastel_lite.trees import Tree, act

DOT_MISSING = (
    "Graphviz's `dot` program was not found, so trees cannot be drawn as SVG. Install it with "
    "`sudo apt-get install graphviz` (Debian/Ubuntu), `brew install graphviz` (macOS) or "
    "`conda install graphviz`, or run `make lab`, which sets it up. Text rendering "
    "(`print_tree`) works without it."
)


def _names(
    env_id: str | None, obs_names: Sequence[str] | None, action_names: Sequence[str] | None
) -> tuple[Sequence[str] | None, Sequence[str] | None]:
    if env_id is not None:
        info = env_info(env_id)
        obs_names = info.obs_names if obs_names is None else obs_names
        action_names = info.action_names if action_names is None else action_names
    return obs_names, action_names


@lru_cache(maxsize=1024)
def _svg_of_dot(dot: str) -> str:
    try:
        svg = graphviz.Source(dot).pipe(format="svg", encoding="utf-8")
    except graphviz.ExecutableNotFound as e:
        raise RuntimeError(DOT_MISSING) from e
    return svg[svg.index("<svg"):]  # drop the XML prolog so the markup embeds in HTML


def tree_svg(
    tree: Tree,
    env_id: str | None = None,
    obs_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
) -> str:
    """Return SVG markup (starting at `<svg`) of `tree`, labelled with `env_id`'s names.

    Explicit `obs_names` / `action_names` override the env's. Raises `RuntimeError` saying how
    to install Graphviz when `dot` is missing.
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


@dataclass(frozen=True)
class TreeView:
    """A tree with its env: SVG in notebooks (text if Graphviz is missing), rules when printed."""

    tree: Tree
    env_id: str | None = None

    def _repr_svg_(self) -> str | None:
        return svg_or_none(self.tree, self.env_id)

    def __str__(self) -> str:
        return tree_text(self.tree, self.env_id)


def pair_html(
    tree_a: Tree, tree_b: Tree, env_id: str | None = None, titles: tuple[str, str] = ("A", "B")
) -> str:
    """Return HTML showing two trees side by side, each under its title (for widgets and notebooks)."""
    cells = []
    for tree, title in zip((tree_a, tree_b), titles):
        cells.append(
            '<div style="flex:1; min-width:0; overflow:auto; text-align:center">'
            f"<h4>{html.escape(title)}</h4>{tree_svg(tree, env_id)}</div>"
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


def show_pair(tree_a: Tree, tree_b: Tree, env_id: str | None = None, titles: tuple[str, str] = ("A", "B")) -> PairView:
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
