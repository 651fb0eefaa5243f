"""Rendering: Graphviz SVG with env names and action colours, text for terminals, notebook reprs."""

import xml.etree.ElementTree as ET

import matplotlib.pyplot as plt
import numpy as np
import pytest

from pastel_lite import render
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.tree_formats import ACTION_COLORS, to_text
from pastel_lite.trees import Leaf, Split, act


TINY = Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(1)), Leaf(1))
SVG = "{http://www.w3.org/2000/svg}"


def _texts_and_fills(svg):
    root = ET.fromstring(svg)  # well-formed XML, nothing before <svg
    assert root.tag == f"{SVG}svg"
    texts = [t.text for t in root.iter(f"{SVG}text")]
    fills = {p.get("fill") for p in root.iter(f"{SVG}path")}
    return texts, fills


def test_svg_shows_env_names_branch_labels_and_action_colours():
    texts, fills = _texts_and_fills(render.tree_svg(TINY, CARTPOLE))
    assert sorted(texts) == sorted(
        ["theta <= 0.05", "theta_dot <= -0.5", "left", "right", "right", "true", "false", "true", "false"]
    )
    assert {ACTION_COLORS[0].lower(), ACTION_COLORS[1].lower()} <= fills


def test_svg_of_a_single_leaf_and_name_overrides():
    texts, fills = _texts_and_fills(render.tree_svg(Leaf(2), POTHOLE))
    assert texts == ["lane 2"] and ACTION_COLORS[2].lower() in fills
    texts, _ = _texts_and_fills(render.tree_svg(Split(0, 25.0, Leaf(0), Leaf(1)), POTHOLE, obs_names=["pos"]))
    assert "pos <= 25" in texts and "lane 1" in texts
    texts, _ = _texts_and_fills(render.tree_svg(Split(0, 25.0, Leaf(0), Leaf(1))))
    assert {"obs[0] <= 25", "action 0", "action 1"} <= set(texts)


def test_trees_and_views_display_richly_in_notebooks():
    assert TINY._repr_svg_() == render.tree_svg(TINY)
    view = render.TreeView(TINY, CARTPOLE)
    assert view._repr_svg_() == render.tree_svg(TINY, CARTPOLE)
    assert str(view) == to_text(TINY, ("x", "x_dot", "theta", "theta_dot"), ("left", "right"))


def test_missing_dot_gives_install_instructions(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # no `dot` in an empty folder
    render._svg_of_dot.cache_clear()
    tree = Split(0, 1.0, Leaf(0), Leaf(2))  # not drawn elsewhere in this file
    with pytest.raises(RuntimeError, match=r"`dot` program was not found.*apt-get install graphviz"):
        render.tree_svg(tree, POTHOLE)
    assert render.svg_or_none(tree, POTHOLE) is None
    assert tree._repr_svg_() is None  # IPython then falls back to repr()
    render._svg_of_dot.cache_clear()


def test_print_tree_writes_the_named_rules(capsys):
    render.print_tree(Split(0, 12.5, Leaf(0), Leaf(2)), POTHOLE)
    assert capsys.readouterr().out == (
        "|--- x <= 12.5\n|   |--- action: lane 0\n|--- x >  12.5\n|   |--- action: lane 2\n"
    )


def test_pair_html_puts_two_titled_svgs_side_by_side():
    page = render.pair_html(TINY, Leaf(0), CARTPOLE, titles=("left <tree>", "right"))
    assert page.count("<svg") == 2 and "display:flex" in page
    assert "<h4>left &lt;tree&gt;</h4>" in page and page.index("theta") < page.index("<h4>right</h4>")
    assert render.show_pair(TINY, Leaf(0), CARTPOLE, ("left <tree>", "right"))._repr_html_() == page


def test_action_strip_colours_each_position_by_the_tree_action():
    tree = Split(0, 12.5, Leaf(0), Split(0, 30.0, Leaf(2), Leaf(1)))
    ax = render.plot_action_strip(tree, POTHOLE, 0.0, 50.0, resolution=101)
    image = np.asarray(ax.get_images()[0].get_array())
    np.testing.assert_array_equal(image[0], act(tree, np.linspace(0, 50, 101)[:, None]))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["lane 0", "lane 1", "lane 2"]
    plt.close(ax.figure)
    with pytest.raises(ValueError, match="needs one observation variable; CartPole-v1 has 4"):
        render.plot_action_strip(TINY, CARTPOLE, 0.0, 1.0)
    with pytest.raises(ValueError, match="need low < high"):
        render.plot_action_strip(tree, POTHOLE, 5.0, 5.0)
