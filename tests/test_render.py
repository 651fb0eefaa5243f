"""Rendering: Graphviz SVG with env names and action colours, text for terminals, notebook reprs,
behaviour pictures. Drawing without Graphviz is tested in test_render_nodot.py."""

import io
import xml.etree.ElementTree as ET

import gymnasium
import matplotlib.image
import matplotlib.pyplot as plt
import matplotlib.text
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pastel_lite import pothole, render
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.rollout import rollout_trees
from pastel_lite.tree_formats import ACTION_COLORS, to_text
from pastel_lite.trees import Leaf, Split, act, depth
from tests.strategies import random_trees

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
        [
            "pole_angle <= 0.05",
            "pole_angular_velocity <= -0.5",
            "left",
            "right",
            "right",
            "true",
            "false",
            "true",
            "false",
        ]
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
    names = ("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity")
    assert str(view) == to_text(TINY, names, ("left", "right"))


def test_print_tree_writes_the_named_rules(capsys):
    render.print_tree(Split(0, 12.5, Leaf(0), Leaf(2)), POTHOLE)
    assert capsys.readouterr().out == (
        "|--- x <= 12.5\n|   |--- action: lane 0\n|--- x >  12.5\n|   |--- action: lane 2\n"
    )


def test_pair_html_puts_two_titled_svgs_side_by_side():
    page = render.pair_html(TINY, Leaf(0), CARTPOLE, titles=("left <tree>", "right"))
    assert page.count("<svg") == 2 and "display:flex" in page
    assert "<h4>left &lt;tree&gt;</h4>" in page and page.index("pole_angle") < page.index("<h4>right</h4>")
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


# --- behaviour pictures ----------------------------------------------------------------------


def _full_tree(env_id, d, lo, hi, features, k=0):
    """A complete tree of depth `d` splitting `features[level]` at the midpoint of `[lo, hi]`."""
    if d == 0:
        return Leaf(k % (3 if env_id == POTHOLE else 2))
    mid = (lo + hi) / 2
    f = features[d % len(features)]
    return Split(
        f,
        mid,
        _full_tree(env_id, d - 1, lo, mid, features, 2 * k),
        _full_tree(env_id, d - 1, mid, hi, features, 2 * k + 1),
    )


DEEP = {POTHOLE: _full_tree(POTHOLE, 6, 0.0, 50.0, [0]), CARTPOLE: _full_tree(CARTPOLE, 6, -0.3, 0.3, [2, 3])}
BALANCER = Split(2, 0.0, Split(3, 0.3, Leaf(0), Leaf(1)), Split(3, -0.3, Leaf(0), Leaf(1)))
DRIFTER = Split(3, 0.0, Leaf(0), Leaf(1))  # keeps the pole up but lets the cart run off
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("env_id", [POTHOLE, CARTPOLE])
@pytest.mark.parametrize("kind", ["leaf", "deep"])
def test_behaviour_png_is_a_480_by_240_png(env_id, kind):
    tree = Leaf(1) if kind == "leaf" else DEEP[env_id]
    assert kind == "leaf" or depth(tree) == 6
    png = render.behaviour_png(tree, env_id, seed=3)
    assert png.startswith(PNG_MAGIC)
    pixels = matplotlib.image.imread(io.BytesIO(png))
    assert pixels.shape == (240, 480, 4)
    assert pixels[..., :3].std() > 0.05  # something is drawn, not a blank canvas


@pytest.mark.parametrize("env_id", [POTHOLE, CARTPOLE])
def test_behaviour_pictures_use_no_text_below_8_points(env_id):
    fig = render.behaviour_figure(DEEP[env_id], env_id, 0)
    fig.canvas.draw()  # tick labels get their text when drawn
    texts = [t for t in fig.findobj(matplotlib.text.Text) if t.get_text() and t.get_visible()]
    assert len(texts) > 8 and min(t.get_fontsize() for t in texts) >= 8


def test_behaviour_png_is_deterministic_and_cached():
    tree = DEEP[POTHOLE]
    first = render.behaviour_png(tree, POTHOLE, seed=5)
    assert render.behaviour_png(tree, POTHOLE, seed=5) is first  # cached
    render._behaviour_png.cache_clear()
    render._episode.cache_clear()
    assert render.behaviour_png(tree, POTHOLE, seed=5) == first  # redrawn: the same bytes
    assert render.behaviour_png(tree, POTHOLE, seed=6) != first  # another episode, another picture


def _independent_pothole_episode(tree, seed):
    """Steps, hits, potholes met and lane changes from the env's docstring, in plain Python: moves from
    `default_rng(seed)`, a hit when `[x, x + u]` meets a closed pothole interval of the lane."""
    moves = np.random.default_rng(seed).uniform(pothole.U_LOW, pothole.U_HIGH, pothole.MAX_STEPS)
    x, steps, hits, met, lanes = 0.0, 0, 0, set(), []
    while x < pothole.LENGTH:
        lane = int(act(tree, np.array([[x]], dtype=np.float32))[0])
        u = moves[steps]
        holes = {(lane, start) for start, end in pothole.POTHOLES[lane] if x <= end and x + u >= start}
        hits, met = hits + bool(holes), met | holes
        lanes.append(lane)
        x, steps = x + u, steps + 1
    changes = sum(a != b for a, b in zip(lanes, lanes[1:]))
    return steps, hits, len(met), changes


@pytest.mark.parametrize(
    "tree",
    [
        Leaf(0),
        DEEP[POTHOLE],
        pothole.oracle_tree(),
        Split(0, 20.0, Leaf(2), Split(0, 35.0, Leaf(0), Leaf(1))),
    ],
)
@pytest.mark.parametrize("seed", [0, 7])
def test_pothole_summary_matches_the_evaluator_and_the_env_docstring(tree, seed):
    summary = render.behaviour_summary(tree, POTHOLE, seed)
    rolled = rollout_trees([tree], POTHOLE, 1, seed=seed)  # the evaluator's vector env, episode `seed`
    assert summary["steps"] == rolled.lengths[0, 0]
    assert summary["lane_changes"] == rolled.lane_changes[0, 0]
    assert summary["return"] == pytest.approx(rolled.returns[0, 0])
    counts = (summary["steps"], summary["hits"], summary["potholes"], summary["lane_changes"])
    assert counts == _independent_pothole_episode(tree, seed)


def test_pothole_picture_marks_each_hit_and_states_the_counts():
    tree = Leaf(0)  # lane 0 has the most potholes
    summary = render.behaviour_summary(tree, POTHOLE, 0)
    assert summary["hits"] > 0 and summary["lane_changes"] == 0
    fig = render.behaviour_figure(tree, POTHOLE, 0)
    ax = fig.axes[0]
    crosses = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert len(crosses) == 1 and len(crosses[0].get_xdata()) == summary["hits"]
    assert summary["hits"] > summary["potholes"] > 1  # a long pothole is hit on several steps
    title = f"{summary['hits']} hits on {summary['potholes']} potholes, 0 lane changes"
    assert ax.get_title().startswith(title)
    assert plt.get_fignums() == []  # no pyplot state


def _independent_cartpole_episode(tree, seed):
    env = gymnasium.make(CARTPOLE)
    obs, _ = env.reset(seed=seed)
    for step in range(1, 501):  # noqa: B007 (the episode length, read after the loop)
        obs, _, terminated, truncated, _ = env.step(int(act(tree, obs[None])[0]))
        if terminated or truncated:
            break
    theta_limit = env.unwrapped.theta_threshold_radians  # gymnasium's own
    reason = "balanced" if truncated else "pole angle" if abs(obs[2]) > theta_limit else "cart position"
    return step, reason


@pytest.mark.parametrize("tree", [Leaf(0), Leaf(1), BALANCER, DRIFTER, DEEP[CARTPOLE]])
def test_cartpole_summary_matches_the_evaluator_and_gymnasium(tree):
    summary = render.behaviour_summary(tree, CARTPOLE, 2)
    rolled = rollout_trees([tree], CARTPOLE, 1, seed=2)
    assert summary["steps"] == rolled.lengths[0, 0] == summary["return"]
    assert (summary["steps"], summary["ended"]) == _independent_cartpole_episode(tree, 2)


@settings(max_examples=40, deadline=None)
@given(st.data(), st.sampled_from([POTHOLE, CARTPOLE]), st.integers(0, 10_000))
def test_summaries_of_random_trees_match_an_independent_rollout(data, env_id, seed):
    tree = data.draw(random_trees(env_id))
    summary = render.behaviour_summary(tree, env_id, seed)
    if env_id == POTHOLE:
        counts = (summary["steps"], summary["hits"], summary["potholes"], summary["lane_changes"])
        assert counts == _independent_pothole_episode(tree, seed)
    else:
        assert (summary["steps"], summary["ended"]) == _independent_cartpole_episode(tree, seed)


def test_cartpole_picture_says_how_long_the_pole_stayed_up():
    ended = {tree: render.behaviour_summary(tree, CARTPOLE, 2) for tree in (Leaf(0), DRIFTER, BALANCER)}
    assert [ended[tree]["ended"] for tree in (Leaf(0), DRIFTER, BALANCER)] == [
        "pole angle",
        "cart position",
        "balanced",
    ]
    fell = render.behaviour_figure(Leaf(0), CARTPOLE, 2).axes[0].get_title()
    assert fell == f"fell after {ended[Leaf(0)]['steps']} steps: pole angle (seed 2)"
    balanced = render.behaviour_figure(BALANCER, CARTPOLE, 2).axes[0].get_title()
    assert balanced == "balanced 500/500 steps (seed 2)"
    angle, position = render.behaviour_figure(Leaf(0), CARTPOLE, 2).axes
    limits = {tuple(line.get_ydata()) for line in angle.get_lines()[:2]}
    assert limits == {(12.0, 12.0), (-12.0, -12.0)}
    assert {tuple(line.get_ydata()) for line in position.get_lines()[:2]} == {(2.4, 2.4), (-2.4, -2.4)}


def test_behaviour_png_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown env id 'Pothole'"):
        render.behaviour_png(Leaf(0), "Pothole")
    with pytest.raises(ValueError, match="tree uses feature 2 but PotholeWorld-v0 observations have 1"):
        render.behaviour_png(Split(2, 0.0, Leaf(0), Leaf(1)), POTHOLE)
    with pytest.raises(ValueError, match="action 2 is out of range; CartPole-v1 has 2 actions"):
        render.behaviour_summary(Leaf(2), CARTPOLE)
    with pytest.raises(ValueError, match="seed must be a non-negative int, got -1"):
        render.behaviour_png(Leaf(0), POTHOLE, seed=-1)
