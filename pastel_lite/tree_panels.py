"""A tree as the labelling view shows it: the drawing, its text rules, its behaviour picture, its features.

All of it is HTML strings (no widget state), so the view can draw the next pair ahead of time.
"""

from __future__ import annotations

import base64
import html
from functools import lru_cache

import numpy as np

from pastel_lite import render
from pastel_lite.trees import Tree, depth, n_leaves

TEXT_RULES_LEAVES = 15
"""Trees with more leaves show their text rules first (the drawing stays one click away)."""
TREE_BOX_HEIGHT = 340
"""Height in px of the scrolling box a tree is drawn in."""
_BAR, _GREY, _OK, _ERR = "#4c72b0", "#999", "#080", "#b00"
"""The view's colours: feature bars, estimate dots, good news, errors."""


def feature_table(f: np.ndarray, names: tuple[str, ...], other: np.ndarray | None = None) -> str:
    """HTML table of the feature values `f` (d,) in [0, 1] with bars; bold where `f` beats `other`."""
    rows = []
    for name, value, rival in zip(names, f, other if other is not None else f):
        weight = "bold" if value > rival else "normal"
        bar = f'<div style="background:{_BAR};width:{100 * value:.0f}px;height:10px"></div>'
        rows.append(
            f'<tr><td style="padding-right:8px">{html.escape(name)}</td>'
            f'<td style="font-weight:{weight};text-align:right;padding-right:8px">{value:.3f}</td>'
            f'<td style="width:104px">{bar}</td></tr>'
        )
    return f'<table style="font-size:13px">{"".join(rows)}</table>'


def natural_svg(svg: str) -> str:
    """Return Graphviz SVG markup that keeps its natural size (page CSS may not shrink it)."""
    return svg.replace("<svg ", '<svg style="max-width:none;height:auto" ', 1)


def png_img(png: bytes, alt: str) -> str:
    """Return an `<img>` element showing `png` inline (a data URL), at most its column's width."""
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}" style="max-width:100%">'


@lru_cache(maxsize=512)
def tree_block(tree: Tree, env_id: str, picture: bool = True) -> str:
    """HTML of `tree` for the view: the drawing (natural size, scrolling), text rules, behaviour picture.

    The text rules are a toggle (`<details>`), open first for trees of more than
    `TEXT_RULES_LEAVES` leaves; without Graphviz only the rules are shown. Cached per tree.
    """
    svg = render.svg_or_none(tree, env_id)
    if svg is None:
        parts = [render.text_html(tree, env_id)]
    else:
        big = n_leaves(tree) > TEXT_RULES_LEAVES
        box = (
            f'<div style="overflow:auto;max-height:{TREE_BOX_HEIGHT}px;border:1px solid #eee">'
            f"{natural_svg(svg)}</div>"
        )
        rules = (
            f'<div style="overflow:auto;max-height:{TREE_BOX_HEIGHT}px;font-size:13px">'
            f"{render.text_html(tree, env_id, notice='')}</div>"
        )
        parts = (
            [_toggle("drawing", box, False), _toggle("text rules", rules, True)]
            if big
            else [box, _toggle("text rules", rules, False)]
        )
    if picture:
        parts.append(
            '<div style="font-size:12px;color:#555;margin-top:4px">one episode:</div>'
            + png_img(render.behaviour_png(tree, env_id), "what the tree does in one episode")
        )
    return "".join(parts)


def _toggle(summary: str, body: str, open_: bool) -> str:
    return (
        f'<details{" open" if open_ else ""}><summary style="cursor:pointer;font-size:13px">'
        f"{summary}</summary>{body}</details>"
    )


def _titled(tree: Tree, env_id: str, caption: str) -> str:
    title = (
        f'<div style="font-weight:bold">{html.escape(caption)} <span style="font-weight:normal;'
        f'color:#666">(depth {depth(tree)}, {n_leaves(tree)} leaves)</span></div>'
    )
    return title + tree_block(tree, env_id)
