"""Conversions: golden text/DOT/Python strings, JSON round trips and errors, scikit-learn import."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from sklearn.tree import DecisionTreeClassifier

from pastel_lite.envs import (
    ACTION_NAMES,
    CARTPOLE,
    LEGACY_OBS_NAMES,
    OBS_NAMES,
    POTHOLE,
    reads_as_obs_names,
)
from pastel_lite.tree_formats import (
    ACTION_COLORS,
    from_dict,
    from_json,
    from_sklearn,
    to_dict,
    to_dot,
    to_json,
    to_python,
    to_text,
    trees_from_json,
    trees_to_json,
)
from pastel_lite.trees import Leaf, Split, act
from tests.strategies import random_trees, trees_with_observations

TINY = Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(1)), Leaf(1))
CP_NAMES = (OBS_NAMES[CARTPOLE], ACTION_NAMES[CARTPOLE])

# --- golden strings ----------------------------------------------------------------------------


def test_text_golden():
    assert to_text(TINY, *CP_NAMES) == (
        "|--- pole_angle <= 0.05\n"
        "|   |--- pole_angular_velocity <= -0.5\n"
        "|   |   |--- action: left\n"
        "|   |--- pole_angular_velocity >  -0.5\n"
        "|   |   |--- action: right\n"
        "|--- pole_angle >  0.05\n"
        "|   |--- action: right\n"
    )
    assert to_text(Split(0, 1 / 3, Leaf(0), Leaf(2))) == (
        "|--- obs[0] <= 0.3333\n|   |--- action: 0\n|--- obs[0] >  0.3333\n|   |--- action: 2\n"
    )
    assert to_text(Leaf(1), *CP_NAMES) == "|--- action: right\n"


HEADER = (
    "digraph tree {\n"
    "  ordering=out;\n"
    '  node [shape=box, style="rounded,filled", fillcolor="white", fontname="Helvetica"];\n'
    '  edge [fontname="Helvetica", fontsize=10];\n'
)


def test_dot_golden():
    assert to_dot(TINY, *CP_NAMES) == HEADER + (
        '  n0 [label="pole_angle <= 0.05"];\n'
        '  n1 [label="pole_angular_velocity <= -0.5"];\n'
        '  n2 [label="left", fillcolor="#56B4E9"];\n'
        '  n1 -> n2 [label="true"];\n'
        '  n3 [label="right", fillcolor="#E69F00"];\n'
        '  n1 -> n3 [label="false"];\n'
        '  n0 -> n1 [label="true"];\n'
        '  n4 [label="right", fillcolor="#E69F00"];\n'
        '  n0 -> n4 [label="false"];\n'
        "}\n"
    )


def test_dot_single_leaf_default_names_and_escaping():
    assert to_dot(Leaf(2)) == HEADER + '  n0 [label="action 2", fillcolor="#009E73"];\n}\n'
    dot = to_dot(Split(0, 2.0, Leaf(0), Leaf(1)), obs_names=['the "x"'], action_names=["a\\b", "c"])
    assert 'label="the \\"x\\" <= 2"' in dot and 'label="a\\\\b"' in dot


def test_dot_colours_follow_the_action_not_the_position():
    for a in range(3):
        dot = to_dot(Split(0, 1.0, Leaf(a), Leaf(a)), *([OBS_NAMES[POTHOLE], ACTION_NAMES[POTHOLE]]))
        assert dot.count(f'fillcolor="{ACTION_COLORS[a]}"') == 2


def test_python_golden_with_and_without_names():
    assert to_python(TINY, *CP_NAMES) == (
        "def policy(obs):\n"
        '    """Return the action (an int) of the tree policy for one observation."""\n'
        "    pole_angle = obs[2]\n"
        "    pole_angular_velocity = obs[3]\n"
        "    if pole_angle <= 0.05:\n"
        "        if pole_angular_velocity <= -0.5:\n"
        "            return 0  # left\n"
        "        else:\n"
        "            return 1  # right\n"
        "    else:\n"
        "        return 1  # right\n"
    )
    assert to_python(Leaf(1), name="always_right") == (
        "def always_right(obs):\n"
        '    """Return the action (an int) of the tree policy for one observation."""\n'
        "    return 1\n"
    )
    # names that are not identifiers stay comments, written as string literals
    assert "if obs[0] <= 2.0:  # 'car x'" in to_python(Split(0, 2.0, Leaf(0), Leaf(1)), ["car x"])
    assert "return 2  # 'lane 2'" in to_python(Leaf(2), action_names=ACTION_NAMES[POTHOLE])


def _compile(source, name="policy"):
    namespace = {}
    exec(source, namespace)
    return namespace[name]


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_python_source_acts_like_act(data):
    env_id, tree, obs = data.draw(trees_with_observations())
    names = data.draw(st.sampled_from([(None, None), (OBS_NAMES[env_id], ACTION_NAMES[env_id])]))
    policy = _compile(to_python(tree, *names))
    got = [policy(row) for row in obs]
    assert all(type(a) is int for a in got)
    np.testing.assert_array_equal(got, act(tree, obs))


def test_renderers_reject_bad_names_and_trees():
    with pytest.raises(ValueError, match="tree uses feature 2 but only 1 feature names were given"):
        to_text(TINY, obs_names=["x"])
    with pytest.raises(ValueError, match="name must be a Python identifier, got 'my policy'"):
        to_python(TINY, name="my policy")
    with pytest.raises(ValueError, match=r"tree\.left\.threshold: threshold must be finite"):
        to_dot(Split(0, 1.0, Split(0, float("nan"), Leaf(0), Leaf(1)), Leaf(0)))


# --- JSON --------------------------------------------------------------------------------------


def test_json_golden_with_env_names():
    doc = json.loads(to_json(Split(0, 12.5, Leaf(0), Leaf(2)), POTHOLE))
    assert doc == {
        "schema": "pastel_lite/tree",
        "version": 1,
        "env_id": "PotholeWorld-v0",
        "obs_names": ["x"],
        "action_names": ["lane 0", "lane 1", "lane 2"],
        "tree": {"feature": 0, "threshold": 12.5, "left": {"action": 0}, "right": {"action": 2}},
    }
    assert json.loads(to_json(Leaf(1))) == {"schema": "pastel_lite/tree", "version": 1, "tree": {"action": 1}}


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_json_round_trip_is_exact(data):
    env_id = data.draw(st.sampled_from([CARTPOLE, POTHOLE]))
    tree = data.draw(random_trees(env_id))
    with_env = data.draw(st.booleans())
    text = to_json(tree, env_id if with_env else None, indent=data.draw(st.sampled_from([None, 2])))
    assert from_json(text) == tree
    assert from_json(text, env_id) == tree
    assert from_dict(to_dict(tree)) == tree


@settings(max_examples=20, deadline=None)
@given(st.lists(random_trees(POTHOLE, max_depth=3), max_size=6))
def test_tree_list_round_trip(forest):
    bundle = trees_from_json(trees_to_json(forest, POTHOLE, extra={"seed": 3, "note": "Π0"}))
    assert bundle.trees == forest and bundle.env_id == POTHOLE and bundle.extra == {"seed": 3, "note": "Π0"}
    trees, env_id, extra = trees_from_json(trees_to_json(forest, None))
    assert (trees, env_id, extra) == (forest, None, {})


def _doc(tree_dict, **top):
    return json.dumps({"schema": "pastel_lite/tree", "version": 1, **top, "tree": tree_dict})


LEAF = {"action": 0}


@pytest.mark.parametrize(
    "text, message",
    [
        (
            '{"schema": "pastel_lite/tree", "version": 1,\n "tree": {"action": 0,}}',
            r"malformed JSON at line 2, column \d+: ",
        ),  # the json module's own words vary by Python version
        ("[1, 2]", 'not a pastel_lite tree document: expected an object with "schema": "pastel_lite/tree"'),
        (
            json.dumps({"schema": "pastel_lite/trees", "version": 1, "trees": []}),
            "read it with trees_from_json",
        ),
        (
            _doc(LEAF).replace('"version": 1', '"version": 2'),
            "schema version 2, this pastel_lite reads up to 1; upgrade pastel_lite",
        ),
        (
            _doc(LEAF).replace('"version": 1', '"version": "1"'),
            "version: expected a positive integer, got '1'",
        ),
        (_doc(LEAF, comment="hi"), r"unknown top-level field\(s\) \['comment'\]"),
        (json.dumps({"schema": "pastel_lite/tree", "version": 1}), 'missing top-level field "tree"'),
        (
            _doc({"feature": 0, "threshold": 1.0, "left": LEAF, "right": {"action": 1, "colour": "red"}}),
            r"tree\.right: unknown field\(s\) \['colour'\]; a leaf has exactly the fields \['action'\]",
        ),
        (
            _doc({"feature": 0, "threshold": 1.0, "left": LEAF}),
            r"tree: missing field\(s\) \['right'\]; a split has exactly the fields",
        ),
        (
            _doc({"feature": 0, "threshold": 1.0, "left": [0], "right": LEAF}),
            r"tree\.left: expected an object",
        ),
        (
            _doc({"feature": -1, "threshold": 1.0, "left": LEAF, "right": LEAF}),
            r"tree\.feature: expected a non-negative integer below 2\*\*31, got -1",
        ),
        (
            _doc({"feature": 1.0, "threshold": 1.0, "left": LEAF, "right": LEAF}),
            r"tree\.feature: expected a non-negative integer below 2\*\*31, got 1\.0",
        ),
        (
            _doc({"feature": 0, "threshold": "1", "left": LEAF, "right": LEAF}),
            r"tree\.threshold: expected a number",
        ),
        (
            _doc({"feature": 0, "threshold": True, "left": LEAF, "right": LEAF}),
            r"tree\.threshold: expected a number",
        ),
        (
            '{"schema": "pastel_lite/tree", "version": 1, "tree": '
            '{"feature": 0, "threshold": 1, "left": {"action": 0}, "right": '
            '{"feature": 0, "threshold": NaN, "left": {"action": 0}, "right": {"action": 1}}}}',
            r"tree\.right\.threshold: threshold must be finite, got nan",
        ),
        (_doc({"action": True}), r"tree\.action: expected a non-negative integer below 2\*\*31, got True"),
        (
            _doc({"feature": 4, "threshold": 1.0, "left": LEAF, "right": LEAF}, env_id=CARTPOLE),
            r"tree\.feature: feature 4 is out of range; CartPole-v1 observations have 4 "
            r"\(cart_position, cart_velocity, pole_angle, pole_angular_velocity\)",
        ),
        (
            _doc({"action": 3}, env_id=POTHOLE),
            r"tree\.action: action 3 is out of range; PotholeWorld-v0 has 3",
        ),
        (_doc(LEAF, env_id="Nope-v0"), "unknown env id 'Nope-v0'"),
        (
            _doc(LEAF, env_id=POTHOLE, obs_names=["position"]),
            r"obs_names: the document says \['position'\] but PotholeWorld-v0 has \['x'\]",
        ),
        (b"\xff", "malformed JSON: the bytes are not UTF-8 text"),
        (None, "expected JSON text"),
    ],
)
def test_from_json_rejects_bad_input_with_a_located_message(text, message):
    with pytest.raises(ValueError, match=message):
        from_json(text)


def test_json_env_checks():
    with pytest.raises(ValueError, match="saved for 'PotholeWorld-v0', not 'CartPole-v1'"):
        from_json(to_json(Leaf(0), POTHOLE), CARTPOLE)
    with pytest.raises(ValueError, match=r"tree\.action: action 2 is out of range; CartPole-v1"):
        from_json(to_json(Leaf(2)), CARTPOLE)
    with pytest.raises(
        ValueError,
        match=r"tree\.feature: feature 2 is out of range; PotholeWorld-v0 observations have 1 \(x\)",
    ):
        to_json(TINY, POTHOLE)
    with pytest.raises(ValueError, match=r"tree\.left\.threshold: threshold must be finite"):
        to_json(Split(0, 1.0, Split(0, float("inf"), Leaf(0), Leaf(1)), Leaf(0)))


def test_tree_list_errors_name_the_tree():
    good = json.loads(trees_to_json([Leaf(0), Leaf(1)], POTHOLE))
    good["trees"][1] = {"action": 5}
    with pytest.raises(ValueError, match=r"trees\[1\]\.action: action 5 is out of range"):
        trees_from_json(json.dumps(good))
    with pytest.raises(ValueError, match="read it with from_json"):
        trees_from_json(to_json(Leaf(0)))
    with pytest.raises(ValueError, match="extra must hold only JSON values"):
        trees_to_json([Leaf(0)], POTHOLE, extra={"rng": np.random.default_rng(0)})


def test_deeply_nested_json_is_rejected():
    node = LEAF
    for _ in range(70):
        node = {"feature": 0, "threshold": 0.0, "left": node, "right": LEAF}
    with pytest.raises(ValueError, match="nested more than 64 levels deep"):
        from_json(_doc(node))


def _nested(levels):
    node = LEAF
    for _ in range(levels):
        node = {"feature": 0, "threshold": 0.0, "left": node, "right": LEAF}
    return node


def test_5000_deep_nesting_raises_value_error_before_parsing():
    split = '{"feature": 0, "threshold": 0, "right": {"action": 0}, "left": '
    deep = _doc(LEAF).replace('{"action": 0}', split * 5000 + '{"action": 0}' + "}" * 5000)
    for reader in (from_json, trees_from_json):
        with pytest.raises(ValueError, match="JSON nested 5002 levels deep, more than the 136"):
            reader(deep)
        with pytest.raises(ValueError, match="JSON nested 5000 levels deep"):
            reader("[" * 5000 + "]" * 5000)
    with pytest.raises(ValueError, match="nested more than 64 levels deep"):
        from_dict(_nested(5000))  # a Python dict this deep: the decoder stops at level 65
    # brackets inside strings do not count: a 200-bracket note in `extra` reads fine
    bundle = trees_from_json(trees_to_json([Leaf(0)], POTHOLE, extra={"note": "[{" * 100 + '"\\'}))
    assert bundle.extra["note"] == "[{" * 100 + '"\\'


@pytest.mark.parametrize(
    "tree_dict, message",
    [
        (
            {"feature": 0, "threshold": 10**400, "left": LEAF, "right": LEAF},
            r"tree\.threshold: threshold is an integer with 401 digits, too large for a float",
        ),
        ({"feature": 0, "threshold": -(10**400), "left": LEAF, "right": LEAF}, "401 digits, too large"),
        ({"action": 10**400}, r"tree\.action: expected a non-negative integer below 2\*\*31, got an integer"),
        ({"feature": 2**31, "threshold": 0.0, "left": LEAF, "right": LEAF}, r"tree\.feature: .*got 2147483"),
    ],
)
def test_huge_numbers_raise_value_error(tree_dict, message):
    with pytest.raises(ValueError, match=message):
        from_json(_doc(tree_dict))
    with pytest.raises(ValueError, match=message):
        from_dict(tree_dict)


def test_numbers_json_cannot_hold_raise_value_error():
    text = _doc({"feature": 0, "threshold": 1.0, "left": LEAF, "right": LEAF})
    with pytest.raises(ValueError, match=r"tree\.threshold: threshold must be finite, got inf"):
        from_json(text.replace("1.0", "1e999"))
    with pytest.raises(ValueError, match="tree.threshold: threshold must be finite, got -inf"):
        from_json(text.replace("1.0", "-Infinity"))
    with pytest.raises(ValueError, match="malformed JSON: a number has more than 4,300 digits"):
        from_json(text.replace("1.0", "9" * 5000))


@pytest.mark.parametrize(
    "text, message",
    [
        (_doc(LEAF).replace('"version": 1', '"version": 1, "version": 2'), "top level: duplicate key 'vers"),
        (
            _doc({"feature": 0, "threshold": 1.0, "left": LEAF, "right": LEAF}).replace(
                '"left": {"action": 0}', '"left": {"action": 0, "action": 1}'
            ),
            r"tree\.left: duplicate key",
        ),
        (
            _doc({"feature": 0, "threshold": 1.0, "left": LEAF, "right": LEAF}).replace(
                '"threshold": 1.0', '"threshold": 1.0, "threshold": 2.0'
            ),
            "tree: duplicate key 'threshold'",
        ),
        (
            trees_to_json([Leaf(0), Leaf(1)], None, {"a": [{"b": 1}]}).replace('"b": 1', '"b": 1, "b": 1'),
            r"extra\.a\[0\]: duplicate key 'b'; each field may appear once in an object "
            r"\(remove one of them\)",
        ),
    ],
)
def test_duplicate_keys_are_rejected_with_their_location(text, message):
    reader = trees_from_json if "pastel_lite/trees" in text else from_json
    with pytest.raises(ValueError, match=message):
        reader(text)


@pytest.mark.parametrize("data", [b"\xff", b'{"schema": "\xe9"}', "{}".encode("utf-16"), b"\xef\xbb\xbf{}"])
def test_bytes_that_are_not_utf8_json_raise_value_error(data):
    with pytest.raises(ValueError, match="malformed JSON"):
        from_json(data)
    assert from_json(_doc(LEAF).encode("utf-8")) == Leaf(0)


# --- names in generated source, text and DOT ---------------------------------------------------


INJECTIONS = [
    "right\nimport os; os.system('echo pwned')",
    "x\rprint(1)",
    "a\x00b",
    "tab\there",
    "bidi\u202eevil",
    "line\u2028separator",
]


@pytest.mark.parametrize("bad", INJECTIONS)
def test_renderers_refuse_names_with_control_characters(bad):
    for render in (to_python, to_text, to_dot):
        with pytest.raises(ValueError, match="holds the control character .*; a name must be one line"):
            render(TINY, ["x", "x_dot", "theta", bad], ["left", "right"])
        with pytest.raises(ValueError, match=r"action name 1 \(.*\) holds the control character"):
            render(TINY, None, ["left", bad])


def _names_in_code(source):
    import ast

    module = ast.parse(source)
    (function,) = module.body
    assert isinstance(function, ast.FunctionDef)
    code = (ast.Call, ast.Import, ast.ImportFrom, ast.Attribute)
    assert not [n for n in ast.walk(module) if isinstance(n, code)]
    return {n.id for n in ast.walk(module) if isinstance(n, ast.Name)}


@pytest.mark.parametrize(
    "obs_names, action_names, variables",
    [
        (["x", "x_dot", "theta", "theta_dot"], ["left", "right"], {"obs", "theta", "theta_dot"}),
        (["a", "b", "x'); import os; os.system('ls')  #", "d"], ["l", "r"], {"obs"}),  # quotes: a literal
        (["a", "b", "class", "d"], ["'''", '"""'], {"obs"}),  # a keyword; docstring quotes
        (["a", "b", "ｏｂｓ", "d"], ["l", "r"], {"obs"}),  # fullwidth: Python reads it as `obs`
        (["a", "b", "ﬁ", "fi"], ["l", "r"], {"obs"}),  # the same name to Python (NFKC)
    ],
)
def test_to_python_writes_names_only_as_identifiers_or_string_literals(obs_names, action_names, variables):
    source = to_python(TINY, obs_names, action_names)
    assert _names_in_code(source) == variables
    policy = _compile(source)
    obs = np.array([[0, 0, 0.05, -0.5], [0, 0, 0.05, 0], [0, 0, 0.06, -1.0]])
    assert [policy(row) for row in obs] == act(TINY, obs).tolist() == [0, 1, 1]
    if "import" in obs_names[2]:
        assert "# \"x'); import os; os.system('ls')  #\"" in source  # a string literal inside a comment


# --- scikit-learn ------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.sampled_from([[0, 1], [0, 2], [0, 1, 2], [1]]))
def test_from_sklearn_predicts_like_the_classifier(seed, max_depth, labels):
    rng = np.random.default_rng(seed)
    # float32-representable inputs: sklearn compares float32(x) <= threshold, we compare x
    X = rng.normal(size=(300, 4)).astype(np.float32).astype(float)
    y = np.array(labels)[(X[:, 0] + X[:, 2] > 0).astype(int) % len(labels)]
    y[rng.random(300) < 0.2] = rng.choice(labels)
    clf = DecisionTreeClassifier(max_depth=max_depth, random_state=0).fit(X, y)
    tree = from_sklearn(clf)
    X_test = rng.normal(size=(500, 4)).astype(np.float32).astype(float)
    np.testing.assert_array_equal(act(tree, X_test), clf.predict(X_test))
    assert type(tree) is Leaf or type(tree.threshold) is float


def test_from_sklearn_errors():
    with pytest.raises(ValueError, match="call clf.fit first"):
        from_sklearn(DecisionTreeClassifier())
    clf = DecisionTreeClassifier().fit(np.zeros((4, 1)), ["a", "b", "a", "b"])
    with pytest.raises(ValueError, match=r"non-negative integer actions, got \['a', 'b'\]"):
        from_sklearn(clf)
    multi = DecisionTreeClassifier().fit(np.arange(4.0)[:, None], np.array([[0, 1], [1, 0], [0, 1], [1, 0]]))
    with pytest.raises(ValueError, match="single-output classifier, got 2 outputs"):
        from_sklearn(multi)


# --- legacy observation names ------------------------------------------------------------------


def test_documents_with_legacy_cartpole_obs_names_read_to_the_same_tree():
    data = Path(__file__).resolve().parents[1] / "pastel_lite" / "data"
    old = json.loads((data / "references" / "CartPole-v1.json").read_text())["entries"]["0"]["tree_max"]
    assert json.loads(old)["obs_names"] == ["x", "x_dot", "theta", "theta_dot"]  # a shipped, older document
    tree = from_json(old)
    assert from_json(to_json(tree, CARTPOLE)) == tree == from_json(old, CARTPOLE)
    new = json.loads(old) | {"obs_names": list(OBS_NAMES[CARTPOLE])}
    assert from_json(json.dumps(new)) == tree
    population = (data / "populations" / "CartPole-v1.json").read_text()
    assert json.loads(population)["obs_names"] == list(LEGACY_OBS_NAMES[CARTPOLE][0])
    assert len(trees_from_json(population)[0]) > 0


def test_mixed_or_unknown_obs_names_are_still_refused():
    doc = json.loads(to_json(TINY, CARTPOLE))
    for names in (["x", "x_dot", "pole_angle", "pole_angular_velocity"], ["x"], "x"):
        with pytest.raises(ValueError, match="obs_names: the document says .* but CartPole-v1 has"):
            from_json(json.dumps(doc | {"obs_names": names}))
    assert POTHOLE not in LEGACY_OBS_NAMES  # PotholeWorld's `x` never changed
    assert reads_as_obs_names(CARTPOLE, ["x", "x_dot", "theta", "theta_dot"])
    assert not reads_as_obs_names(POTHOLE, ["x", "x_dot", "theta", "theta_dot"])
    with pytest.raises(ValueError, match="unknown env id 'Nope-v0'"):
        reads_as_obs_names("Nope-v0", ["x"])
