"""Draw tree policies: SVG trees, text rules, pairs side by side, the action strip of a 1-D policy.

With `behaviour_pictures` (what a tree does in one episode; re-exported here), the only module
that touches graphviz or matplotlib for trees. The trees are described by the pure
`tree_formats.to_dot` / `to_text`, so the names and colours come from one place. Trees are laid
out by Graphviz's `dot`, else by `graphviz-pure` (the same layout engine as a pip package), else
shown as coloured text rules (`tree_html`).
"""

from __future__ import annotations

import html
import shutil
import subprocess
import sys
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, TextIO

import graphviz
import numpy as np

from pastel_lite.behaviour_pictures import (  # noqa: F401  (re-exported: render is where they are used)
    DPI,
    FIGSIZE,
    FONT,
    THETA_LIMIT,
    X_LIMIT,
    _behaviour_png,
    _episode,
    behaviour_figure,
    behaviour_png,
    behaviour_summary,
)
from pastel_lite.envs import env_info
from pastel_lite.tree_formats import ACTION_COLORS, to_dot, to_text
from pastel_lite.trees import Tree, act, leaf_actions, set_picture

DOT_MISSING = (
    "Trees cannot be drawn as SVG: neither Graphviz's `dot` program nor `graphviz-pure` was found. "
    'Install either one: `pip install graphviz-pure` (or `pip install "pastel-lite[render]"`, '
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
            svg = subprocess.run(
                [program, "-Tsvg"],
                input=dot,
                capture_output=True,
                text=True,
                encoding="utf-8",
                check=True,
                timeout=60,
            ).stdout
    except graphviz.ExecutableNotFound as e:
        raise RuntimeError(DOT_MISSING) from e
    except subprocess.CalledProcessError as e:
        raise RuntimeError(f"{program} could not draw the tree: {e.stderr.strip()[:500]}") from e
    except (OSError, subprocess.TimeoutExpired) as e:
        raise RuntimeError(f"{program} could not be run ({e}). {DOT_MISSING}") from e
    if "<svg" not in svg:
        raise RuntimeError(f"{program} returned no SVG; its output starts {svg[:80]!r}")
    return svg[svg.index("<svg") :]  # drop the XML prolog so the markup embeds in HTML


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


set_picture(svg_or_none)  # what trees show in notebooks (trees cannot import this module)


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
            line = (
                f'{html.escape(head + sep)}<span style="background:{color}; padding:0 0.3em">'
                f"{html.escape(name)}</span>"
            )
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
    ax.imshow(
        actions[None, :],
        aspect="auto",
        cmap=colors,
        vmin=-0.5,
        vmax=info.n_actions - 0.5,
        extent=(low, high, 0, 1),
        interpolation="nearest",
    )
    ax.set_yticks([])
    ax.set_xlabel(info.obs_names[0])
    handles = [Patch(color=colors(a), label=name) for a, name in enumerate(info.action_names)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    return ax
