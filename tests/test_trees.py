"""Tree values, structure queries, acting against a per-sample reference, validation."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pastel_lite import trees
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.trees import (
    Leaf,
    Split,
    act,
    compile_trees,
    depth,
    features_used,
    leaf_actions,
    n_leaves,
    n_splits,
    nodes,
    path_conditions,
    reaches,
    replace_at,
    simplify,
    split_features,
    subtree_at,
    validate,
)
from tests.strategies import observations, random_trees, trees_with_observations

# pole_angle <= 0.05 ? (pole_angular_velocity <= -0.5 ? left : right) : right
TINY = Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(1)), Leaf(1))


def reference_act(tree, row):
    """Walk one observation down the tree, the obvious way."""
    while isinstance(tree, Split):
        tree = tree.left if row[tree.feature] <= tree.threshold else tree.right
    return tree.action


# --- values ------------------------------------------------------------------------------------


def test_trees_are_values_equal_by_structure_and_deduplicate_in_sets():
    same = Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(1)), Leaf(1))
    assert same == TINY and hash(same) == hash(TINY) and same is not TINY
    assert len({TINY, same, Leaf(1), Leaf(1), Split(2, 0.06, Leaf(0), Leaf(1))}) == 3
    assert TINY != Split(2, 0.05, Split(3, -0.5, Leaf(1), Leaf(0)), Leaf(1))


def test_trees_are_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        TINY.threshold = 1.0  # type: ignore[misc]


def test_repr_is_readable_and_evaluates_back():
    assert repr(TINY) == "Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(1)), Leaf(1))"
    assert eval(repr(TINY)) == TINY


# --- structure ---------------------------------------------------------------------------------


def test_structure_queries_on_tiny_tree():
    assert (depth(TINY), n_leaves(TINY), n_splits(TINY)) == (2, 3, 2)
    assert features_used(TINY) == {2, 3} and split_features(TINY) == [2, 3]
    assert leaf_actions(TINY) == [0, 1, 1]
    assert [p for p, _ in nodes(TINY)] == [(), (0,), (0, 0), (0, 1), (1,)]
    assert (depth(Leaf(0)), n_leaves(Leaf(0)), features_used(Leaf(0))) == (0, 1, frozenset())


def test_subtree_replace_and_path_conditions():
    assert subtree_at(TINY, (0, 1)) == Leaf(1)
    assert replace_at(TINY, (0, 1), Leaf(0)) == Split(2, 0.05, Split(3, -0.5, Leaf(0), Leaf(0)), Leaf(1))
    assert replace_at(TINY, (), Leaf(1)) == Leaf(1)
    assert path_conditions(TINY, (0, 1)) == [(2, 0.05, True), (3, -0.5, False)]
    with pytest.raises(ValueError, match=r"path \(1, 0\) runs past a leaf"):
        subtree_at(TINY, (1, 0))
    with pytest.raises(ValueError, match="runs past a leaf"):
        replace_at(TINY, (1, 0), Leaf(0))


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_reaches_partitions_rows_among_leaves_and_matches_act(data):
    tree = data.draw(random_trees(CARTPOLE, max_depth=4))
    obs = data.draw(observations(CARTPOLE, tree))
    leaf_paths = [(p, node) for p, node in nodes(tree) if isinstance(node, Leaf)]
    masks = np.array([reaches(tree, p, obs) for p, _ in leaf_paths])
    assert (masks.sum(axis=0) == 1).all()  # every row reaches exactly one leaf
    leaf_of_row = np.array([leaf_paths[k][1].action for k in masks.argmax(axis=0)])
    np.testing.assert_array_equal(leaf_of_row, act(tree, obs))


def test_simplify_collapses_same_leaf_splits_and_unreachable_branches():
    assert simplify(Split(0, 1.0, Leaf(2), Leaf(2))) == Leaf(2)
    # x <= 2 is always true under x <= 1, and always false under x > 3.
    inner = Split(0, 2.0, Leaf(0), Leaf(1))
    assert simplify(Split(0, 1.0, inner, Leaf(2))) == Split(0, 1.0, Leaf(0), Leaf(2))
    assert simplify(Split(0, 3.0, Leaf(2), inner)) == Split(0, 3.0, Leaf(2), Leaf(1))
    # a split on another feature or inside the interval stays
    keep = Split(0, 1.0, Split(1, 2.0, Leaf(0), Leaf(1)), Split(0, 2.0, Leaf(0), Leaf(1)))
    assert simplify(keep) == keep


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_simplify_keeps_behaviour_and_never_grows(data):
    tree = data.draw(random_trees(POTHOLE))
    obs = data.draw(observations(POTHOLE, tree))
    small = simplify(tree)
    np.testing.assert_array_equal(act(small, obs), act(tree, obs))
    assert n_leaves(small) <= n_leaves(tree) and simplify(small) == small


# --- acting ------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_act_matches_per_sample_reference(data):
    env_id, tree, obs = data.draw(trees_with_observations())
    expected = [reference_act(tree, row) for row in obs]
    got = act(tree, obs)
    assert got.shape == (len(obs),) and got.dtype.kind == "i"
    np.testing.assert_array_equal(got, expected)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_tree_table_acts_with_a_different_tree_per_row(data):
    forest = data.draw(st.lists(random_trees(CARTPOLE, max_depth=5), min_size=1, max_size=8))
    obs = data.draw(observations(CARTPOLE, max_rows=48))
    which = np.array(
        data.draw(st.lists(st.integers(0, len(forest) - 1), min_size=len(obs), max_size=len(obs)))
    )
    table = compile_trees(forest)
    expected = [reference_act(forest[k], row) for k, row in zip(which, obs)]
    np.testing.assert_array_equal(table.act(which, obs), expected)


def previous_table_act(table, tree_index, obs):
    """The node-table descent `TreeTable.act` used before `bind` (kept as an exactness reference)."""
    split = table.feature >= 0
    children = np.empty(2 * len(table.feature), dtype=np.int64)
    children[0::2], children[1::2] = table.right, table.left
    feature0, threshold = np.where(split, table.feature, 0), np.where(split, table.threshold, np.inf)
    node = table.roots.take(np.asarray(tree_index, dtype=np.int64))
    flat = np.asarray(obs).ravel()
    base = np.arange(len(node)) * obs.shape[1]
    for _ in range(table.max_depth):
        goes_left = flat.take(base + feature0.take(node)) <= threshold.take(node)
        node = children.take(2 * node + goes_left)
    return table.action.take(node)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_bound_policy_equals_the_previous_descent_on_float32_and_float64_obs(data):
    env_id = data.draw(st.sampled_from([CARTPOLE, POTHOLE]))
    forest = data.draw(st.lists(random_trees(env_id), min_size=1, max_size=6))
    batches = [data.draw(observations(env_id, tree, max_rows=12)) for tree in forest]  # ties planted
    obs, which = np.concatenate(batches), np.repeat(np.arange(len(forest)), [len(b) for b in batches])
    if env_id == CARTPOLE:
        obs = obs.astype(np.float32)  # what gymnasium's CartPole returns; ties stay exact in float64
    table = compile_trees(forest)
    if data.draw(st.booleans()):  # deepest tree first: each level descends only a prefix of rows
        by_depth = np.argsort([-depth(forest[k]) for k in which], kind="stable")
        obs, which = obs[by_depth], which[by_depth]
    policy = table.bind(which, obs.shape[1])
    for batch in (obs, obs[::-1].copy(), np.zeros_like(obs)):  # bound once, acting on new obs
        expected = [reference_act(forest[k], row.astype(float)) for k, row in zip(which, batch)]
        got = policy(batch)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, previous_table_act(table, which, batch))
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(table.act(which, batch), expected)


def reference_compile(forest):
    """The depth-first node table, built in one pass over all trees (as compile_trees did)."""
    rows = []

    def add(node):
        i = len(rows)
        rows.append([-1, 0.0, i, i, -1])
        if isinstance(node, Leaf):
            rows[i][4] = node.action
        else:
            rows[i][:2] = node.feature, node.threshold
            rows[i][2] = add(node.left)
            rows[i][3] = add(node.right)
        return i

    roots = [add(t) for t in forest]
    return np.array(rows, dtype=object).reshape(-1, 5), roots


@settings(max_examples=40, deadline=None)
@given(st.lists(random_trees(CARTPOLE), min_size=0, max_size=6))
def test_compile_trees_lays_out_every_tree_depth_first_one_after_another(forest):
    forest = forest + forest[:2]  # repeated trees come from the per-tree cache
    table = compile_trees(forest)
    rows, roots = reference_compile(forest)
    for j, name in enumerate(["feature", "threshold", "left", "right", "action"]):
        np.testing.assert_array_equal(getattr(table, name), rows[:, j].astype(float))
    np.testing.assert_array_equal(table.roots, roots)
    np.testing.assert_array_equal(table.depths, [depth(t) for t in forest])
    assert table.max_depth == max(map(depth, forest), default=0)


def test_bound_policy_ties_go_left_at_every_level():
    tree = Split(2, 0.25, Split(3, -0.5, Leaf(0), Leaf(1)), Split(0, 1.5, Leaf(1), Leaf(0)))
    obs = np.array([[0, 0, 0.25, -0.5], [0, 0, 0.25, -0.25], [1.5, 0, 0.5, 0], [1.75, 0, 0.5, 0]])
    for dtype in (np.float32, np.float64):
        np.testing.assert_array_equal(compile_trees([tree]).bind([0] * 4, 4)(obs.astype(dtype)), [0, 1, 1, 0])


def test_bound_policy_of_leaves_only_and_nan_goes_right():
    # `bind` is the rollouts' fast path: it trusts env observations (finite) and does not look for NaN
    table = compile_trees([Leaf(1), Leaf(0)])
    np.testing.assert_array_equal(table.bind([0, 1, 1], 4)(np.zeros((3, 4))), [1, 0, 0])
    nan = np.full((1, 4), np.nan, dtype=np.float32)
    np.testing.assert_array_equal(compile_trees([TINY]).bind([0], 4)(nan), [reference_act(TINY, nan[0])])


def test_act_handles_leaf_and_empty_batches_and_rejects_bad_shapes():
    np.testing.assert_array_equal(act(Leaf(2), np.zeros((3, 1))), [2, 2, 2])
    assert act(TINY, np.zeros((0, 4))).shape == (0,)
    assert compile_trees([TINY]).act([], np.zeros((0, 4))).shape == (0,)
    with pytest.raises(ValueError, match=r"shape \(n, obs_dim\), got shape \(4,\)"):
        act(TINY, np.zeros(4))
    with pytest.raises(ValueError, match="splits on feature 3 but obs has only 1 columns"):
        act(TINY, np.zeros((2, 1)))


@pytest.mark.parametrize(
    "tree, message",
    [
        (Leaf(-1), r"the root: action must be a non-negative int below 2\*\*31 \(an index into the env's"),
        (Split(-1, 0.0, Leaf(0), Leaf(1)), r"the root: feature must be a non-negative int below 2\*\*31 \(a"),
        (Split(0, 0.0, Leaf(0), Split(1, 0.0, Leaf(1), Leaf(-2))), r"path \(1, 1\): action must be .*got -2"),
        (Split(0, 0.0, Leaf(0), Leaf(2.5)), r"node at path \(1,\): action must be .*got 2\.5"),
        (Leaf(10**400), r"action must be a non-negative int below 2\*\*31 .*got 1000000"),
        (Split(0, math.nan, Leaf(0), Leaf(1)), r"the root: threshold must be a number \(not NaN\), got nan"),
        (Split(0, "1", Leaf(0), Leaf(1)), r"threshold must be a number \(not NaN\), got '1'"),
        (Split(0, 10**400, Leaf(0), Leaf(1)), "threshold is an integer too large for a float"),
        (Split(0, 0.0, Leaf(0), "right"), r"node at path \(1,\): expected Leaf or Split, got str"),
        (Split(9, 0.0, Leaf(0), Leaf(1)), "a tree splits on feature 9 but obs has only 4 columns; pass obs"),
    ],
)
def test_act_rejects_hand_built_trees_with_bad_indices(tree, message):
    with pytest.raises(ValueError, match=message):
        act(tree, np.zeros((3, 4)))
    with pytest.raises(ValueError, match=message.split(" but obs")[0]):  # the compiled table checks them too
        compile_trees([Leaf(0), tree]).act([1, 1, 1], np.zeros((3, 4)))


def test_act_names_the_rows_holding_nan():
    obs = np.zeros((30, 4))
    obs[[3, 7], 1] = np.nan
    with pytest.raises(ValueError, match=r"obs has NaN in 2 row\(s\) \(3, 7\); a tree cannot act on NaN"):
        act(TINY, obs)
    obs[:, 0] = np.nan  # also for a leaf, which never reads obs: the input itself is broken
    with pytest.raises(ValueError, match=r"NaN in 30 row\(s\) \(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, \.\.\.\)"):
        compile_trees([Leaf(0)]).act(np.zeros(30, dtype=int), obs.astype(np.float32))
    finite = np.nan_to_num(obs)
    np.testing.assert_array_equal(act(TINY, finite), [reference_act(TINY, r) for r in finite])


def test_tree_table_is_checked_once_when_built_and_bind_checks_its_arguments():
    good = compile_trees([TINY, Leaf(0)])
    arrays = {f: getattr(good, f) for f in ("feature", "threshold", "left", "right", "action", "roots")}
    broken = dict(arrays, action=np.where(arrays["action"] == 0, -1, arrays["action"]))  # a leaf, no action
    with pytest.raises(ValueError, match=r"node 2 is neither a split \(feature >= 0\) nor a leaf"):
        trees.TreeTable(**broken, max_depth=2)
    with pytest.raises(ValueError, match=r"left must index nodes 0\.\.5, got values in 2\.\.9"):
        trees.TreeTable(**dict(arrays, left=np.where(arrays["left"] == 1, 9, arrays["left"])), max_depth=2)
    with pytest.raises(ValueError, match="a tree splits on feature 3 but obs has only 2 columns"):
        good.bind([0, 1], 2)
    with pytest.raises(ValueError, match=r"must lie in 0\.\.1 \(the table holds 2 trees\), got .* 0\.\.2"):
        good.bind([0, 2], 4)
    with pytest.raises(ValueError, match="tree_index has 1 entries but obs has 2 rows"):
        good.act([0], np.zeros((2, 4)))
    assert good.n_features == 4 and compile_trees([Leaf(1)]).n_features == 0


# --- validation --------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(random_trees(CARTPOLE))
def test_random_valid_trees_validate(tree):
    assert validate(tree, CARTPOLE) is tree


@pytest.mark.parametrize(
    "tree, env_id, message",
    [
        (
            Split(7, 0.0, Leaf(0), Leaf(1)),
            CARTPOLE,
            r"the root: tree uses feature 7 but CartPole-v1 observations have 4 "
            r"\(cart_position, cart_velocity, pole_angle, pole_angular_velocity\)",
        ),
        (
            Split(0, 1.0, Leaf(0), Leaf(3)),
            POTHOLE,
            r"path \(1,\): action 3 is out of range; "
            r"PotholeWorld-v0 has 3 actions \(lane 0, lane 1, lane 2\)",
        ),
        (Split(0, math.nan, Leaf(0), Leaf(1)), POTHOLE, "threshold must be finite, got nan"),
        (Split(0, math.inf, Leaf(0), Leaf(1)), POTHOLE, "threshold must be finite, got inf"),
        (Split(0, "1", Leaf(0), Leaf(1)), POTHOLE, "threshold must be a number, got '1'"),
        (Leaf(-1), POTHOLE, "action -1 is out of range"),
        (Leaf(1.0), POTHOLE, "action must be an int, got 1.0"),
        (Split(0, 1.0, Leaf(0), "lane 2"), POTHOLE, r"path \(1,\): expected Leaf or Split, got str"),
    ],
)
def test_validate_names_the_problem(tree, env_id, message):
    with pytest.raises(ValueError, match=message):
        validate(tree, env_id)


def test_validate_enforces_depth_cap():
    deep = Leaf(0)
    for k in range(7):
        deep = Split(0, float(k), deep, Leaf(1))
    with pytest.raises(ValueError, match="depth 7, above the cap of 6 for PotholeWorld-v0"):
        validate(deep, POTHOLE)
    assert validate(deep, POTHOLE, max_depth=7) is deep
    with pytest.raises(ValueError, match="depth 2, above the cap of 1"):
        validate(TINY, CARTPOLE, max_depth=1)
    with pytest.raises(ValueError, match="unknown env id 'Nope-v0'"):
        validate(TINY, "Nope-v0")


def test_conversions_live_in_tree_formats_only():
    from pastel_lite import tree_formats

    assert callable(tree_formats.to_json)
    for name in ("to_json", "from_json", "from_sklearn", "to_dot"):
        assert not hasattr(trees, name)


_AWKWARD = st.one_of(
    st.floats(allow_nan=False),  # inf, -0.0, subnormals, 1e308 ...
    st.sampled_from([0.1 + 0.2, 1 / 3, 5e-324, -0.0, 2.0**53 + 1, 1e-7, 123456.789e10]),
    st.integers(-(2**60), 2**60),
    st.builds(np.float64, st.floats(allow_nan=False, width=32)),
)
_REPR_TREES = st.recursive(
    st.builds(Leaf, st.one_of(st.integers(0, 2**31 - 1), st.builds(np.int64, st.integers(0, 9)))),
    lambda kids: st.builds(Split, st.integers(0, 2**31 - 1), _AWKWARD, kids, kids),
    max_leaves=12,
)


@settings(max_examples=200, deadline=None)
@given(tree=_REPR_TREES)
def test_repr_round_trips_exactly(tree):
    back = eval(repr(tree), {"Leaf": Leaf, "Split": Split})  # noqa: S307
    assert back == tree and repr(back) == repr(tree)
    pairs = [(a, b) for (_, a), (_, b) in zip(nodes(tree), nodes(back))]
    assert all(type(b) is type(a) for a, b in pairs)
    thresholds = [(a.threshold, b.threshold) for a, b in pairs if isinstance(a, Split)]
    assert all(a == b and math.copysign(1, a) == math.copysign(1, b) for a, b in thresholds)  # -0.0 too


@settings(max_examples=60, deadline=None)
@given(forest=st.lists(random_trees(POTHOLE), min_size=1, max_size=5), seed=st.integers(0, 2**16))
def test_compiled_act_equals_the_plain_descent(forest, seed):
    from pastel_lite.trees import act_plain

    rng = np.random.default_rng(seed)
    obs = rng.uniform(-5, 55, size=(int(rng.integers(1, 30)), 1))
    for tree in forest:
        assert np.array_equal(act(tree, obs), act_plain(tree, obs))
    rows = rng.integers(len(forest), size=len(obs))
    expected = [act_plain(forest[r], obs[i : i + 1])[0] for i, r in enumerate(rows)]
    assert np.array_equal(compile_trees(forest).act(rows, obs), expected)
