"""Drawing trees without Graphviz's `dot`: `graphviz-pure` when it is there, else text rules."""

import html
import sys
import xml.etree.ElementTree as ET

import pytest

from pastel_lite import render
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.tree_formats import ACTION_COLORS, to_dot
from pastel_lite.trees import Leaf, Split

TREE = Split(0, 20.0, Leaf(2), Split(0, 35.0, Leaf(0), Leaf(1)))
FAKE_PURE = """#!{python}
import sys
dot = sys.stdin.read()
if {fail}:
    sys.exit("graphviz-pure: syntax error in line 1")
sys.stdout.write('<?xml version="1.0"?>\\n<svg width="10pt" height="10pt"><desc>' + repr(sys.argv[1:])
                 + '</desc><text>' + str(len(dot)) + '</text></svg>\\n')
"""


@pytest.fixture
def no_dot(monkeypatch, tmp_path):
    """PATH is an empty folder (no `dot`, no `graphviz-pure`), nothing beside Python either."""
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setattr(render, "_script_dirs", lambda: [])
    render._svg_of_dot.cache_clear()
    yield empty
    render._svg_of_dot.cache_clear()


def _fake_pure(folder, fail=False):
    script = folder / "graphviz-pure"
    script.write_text(FAKE_PURE.format(python=sys.executable, fail=fail))
    script.chmod(0o755)
    return script


def test_tree_svg_without_any_graphviz_says_how_to_install_one(no_dot):
    with pytest.raises(RuntimeError) as error:
        render.tree_svg(TREE, POTHOLE)
    message = str(error.value)
    for advice in (
        "apt install graphviz",
        "brew install graphviz",
        "pip install graphviz-pure",
        'pip install "pastel-lite[render]"',
    ):
        assert advice in message
    assert "make lab" not in message
    assert render.svg_or_none(TREE, POTHOLE) is None
    assert TREE._repr_svg_() is None  # IPython then falls back to repr()


def test_tree_html_falls_back_to_coloured_rules(no_dot):
    page = render.tree_html(TREE, POTHOLE)
    assert "<svg" not in page and "pip install graphviz-pure" in page
    rules = page[page.index("<pre") :]
    assert html.escape("|--- x <= 20") in rules and html.escape("|   |   |--- action: ") in rules
    colours = [rules.index(f"background:{ACTION_COLORS[a]}") for a in (2, 0, 1)]
    assert colours == sorted(colours)  # the leaves' colours in to_text's order: lane 2, 0, 1
    plain = render.text_html(Leaf(1), CARTPOLE, notice="")
    assert plain.count("<div") == 1 and f"background:{ACTION_COLORS[1]}" in plain and ">right<" in plain


def test_pair_show_pair_and_tree_view_do_not_raise_without_dot(no_dot):
    page = render.pair_html(TREE, Leaf(0), POTHOLE, titles=("A", "B"))
    assert "<svg" not in page and page.count("<pre") == 2 and "<h4>B</h4>" in page
    assert render.show_pair(TREE, Leaf(0), POTHOLE)._repr_html_() == page
    view = render.TreeView(TREE, POTHOLE)
    assert view._repr_svg_() is None
    assert view._repr_html_() == render.tree_html(TREE, POTHOLE)
    assert "x &lt;= 20" in view._repr_html_()


def test_graphviz_pure_on_path_draws_when_dot_is_missing(no_dot):
    _fake_pure(no_dot)
    svg = render.tree_svg(TREE, POTHOLE)
    root = ET.fromstring(svg)  # the prolog is dropped, the markup is well formed
    assert root.tag == "svg" and root.find("desc").text == "['-Tsvg']"
    dot = to_dot(TREE, ("x",), ("lane 0", "lane 1", "lane 2"))
    assert root.find("text").text == str(len(dot))  # the DOT source went in on stdin
    assert render.tree_html(TREE, POTHOLE) == svg
    assert render.pair_html(TREE, TREE, POTHOLE).count("<svg") == 2


def test_graphviz_pure_is_found_beside_python_when_not_on_path(no_dot, monkeypatch, tmp_path):
    scripts = tmp_path / "venv-bin"
    scripts.mkdir()
    _fake_pure(scripts)
    monkeypatch.setattr(render, "_script_dirs", lambda: [str(scripts)])
    assert render._layout_program() == str(scripts / "graphviz-pure")
    assert render.tree_svg(TREE, POTHOLE).startswith("<svg")


def test_a_failing_graphviz_pure_reports_its_error(no_dot):
    _fake_pure(no_dot, fail=True)
    with pytest.raises(RuntimeError, match="could not draw the tree: graphviz-pure: syntax error in line 1"):
        render.tree_svg(TREE, POTHOLE)
    assert "<pre" in render.tree_html(TREE, POTHOLE)  # the notebook still shows the rules
