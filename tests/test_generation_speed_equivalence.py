"""The generation-speed work changed how trees are hashed, walked, fitted and rolled out, not what
comes out. The `reference_*` functions below are reference implementations: the plain code each fast
path must equal (plain sklearn fit, recursive walks, `reaches` on `dataset.obs`, the row-by-row
descent `trees.act_plain`); the fast paths must give the same trees and leave the rng in the same
state."""

import math
import pickle
import threading

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from sklearn.tree import DecisionTreeClassifier

import pastel_lite.dataset as dataset_module
from pastel_lite.envs import CARTPOLE, MAX_DEPTH, POTHOLE, env_info
from pastel_lite.population import load_population
from pastel_lite.tree_formats import from_sklearn
from pastel_lite.tree_operators import crossover, mutate_random, mutate_rebuild, mutate_remove
from pastel_lite.trees import (
    Leaf,
    Split,
    act_plain,
    compile_trees,
    depth,
    nodes,
    reaches,
    replace_at,
    simplify,
    subtree_at,
)
from pastel_lite.viper import Dataset, fit_tree
from tests.strategies import random_trees

# --- reference implementations ----------------------------------------------------------------------


def reference_fit_tree(dataset, max_depth, random_state):
    weights = np.asarray(dataset.weights, float)
    if weights.sum() <= 0:
        weights = np.ones_like(weights)
    clf = DecisionTreeClassifier(max_depth=max_depth, random_state=random_state)
    return from_sklearn(clf.fit(dataset.obs, dataset.actions, sample_weight=weights))


def reference_nodes(tree, path=()):
    yield path, tree
    if isinstance(tree, Split):
        yield from reference_nodes(tree.left, path + (0,))
        yield from reference_nodes(tree.right, path + (1,))


def reference_simplify(tree, bounds=None):
    bounds = bounds or {}
    if isinstance(tree, Leaf):
        return tree
    lo, hi = bounds.get(tree.feature, (-math.inf, math.inf))
    if hi <= tree.threshold:
        return reference_simplify(tree.left, bounds)
    if lo >= tree.threshold:
        return reference_simplify(tree.right, bounds)
    left = reference_simplify(tree.left, {**bounds, tree.feature: (lo, tree.threshold)})
    right = reference_simplify(tree.right, {**bounds, tree.feature: (tree.threshold, hi)})
    if isinstance(left, Leaf) and left == right:
        return left
    return Split(tree.feature, tree.threshold, left, right)


def reference_random_node(tree, rng):
    paths = [path for path, _ in reference_nodes(tree)]
    return paths[rng.integers(len(paths))]


def reference_majority(actions, weights):
    if weights.sum() <= 0:
        weights = np.ones(len(actions))
    return int(np.argmax(np.bincount(actions, weights=weights)))


def reference_crossover(a, b, rng, max_depth):
    na, nb = list(reference_nodes(a)), list(reference_nodes(b))
    level_a, height_a = np.array([[len(p), depth(s)] for p, s in na]).T
    level_b, height_b = np.array([[len(p), depth(s)] for p, s in nb]).T
    ok = (level_a[:, None] + height_b[None, :] <= max_depth) & (
        level_b[None, :] + height_a[:, None] <= max_depth
    )
    i, k = np.argwhere(ok)[rng.integers(ok.sum())]
    (pa, sa), (pb, sb) = na[i], nb[k]
    return reference_simplify(replace_at(a, pa, sb)), reference_simplify(replace_at(b, pb, sa))


def reference_mutate_random(tree, rng, env_id, dataset, max_depth):
    info = env_info(env_id)
    path = reference_random_node(tree, rng)
    node = subtree_at(tree, path)
    here = reaches(tree, path, dataset.obs)
    states = dataset.obs[here] if here.any() else dataset.obs

    def random_test():
        feature = int(rng.integers(info.obs_dim))
        return feature, float(rng.uniform(states[:, feature].min(), states[:, feature].max()))

    if isinstance(node, Split):
        new = Split(*random_test(), node.left, node.right)
    elif len(path) < max_depth and rng.random() < 0.5:
        left, right = rng.choice(info.n_actions, size=2, replace=False)
        new = Split(*random_test(), Leaf(int(left)), Leaf(int(right)))
    else:
        others = [a for a in range(info.n_actions) if a != node.action]
        new = Leaf(int(rng.choice(others)))
    return reference_simplify(replace_at(tree, path, new))


def reference_mutate_rebuild(tree, dataset, rng, max_depth, max_states=1000):
    labels, weights = np.asarray(dataset.actions), np.asarray(dataset.weights, dtype=float)
    path = reference_random_node(tree, rng)
    rows = np.flatnonzero(reaches(tree, path, dataset.obs))
    budget = max_depth - len(path)
    if len(rows) == 0:
        new = Leaf(reference_majority(labels, weights))
    elif budget == 0 or (labels[rows] == labels[rows[0]]).all():
        new = Leaf(reference_majority(labels[rows], weights[rows]))
    else:
        if len(rows) > max_states:
            rows = np.sort(rng.choice(rows, size=max_states, replace=False))
        local = Dataset(dataset.obs[rows], labels[rows], weights[rows])
        new = reference_fit_tree(local, budget, random_state=int(rng.integers(2**31 - 1)))
    return reference_simplify(replace_at(tree, path, new))


def reference_mutate_remove(tree, dataset, rng):
    splits = [path for path, node in reference_nodes(tree) if isinstance(node, Split)]
    path = splits[rng.integers(len(splits))] if splits else ()
    mask = reaches(tree, path, dataset.obs)
    if not mask.any():
        mask = np.ones(len(mask), dtype=bool)
    weights = np.asarray(dataset.weights, dtype=float)
    leaf = Leaf(reference_majority(np.asarray(dataset.actions)[mask], weights[mask]))
    return reference_simplify(replace_at(tree, path, leaf))


# --- the same results ------------------------------------------------------------------------

SHIPPED = {env: load_population(env) for env in (CARTPOLE, POTHOLE)}


def same_draws(new, old, seed):
    """Run `new(rng)` and `old(rng)` from the same seed; both the outputs and the rng states agree."""
    r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
    assert new(r1) == old(r2)
    assert r1.bit_generator.state == r2.bit_generator.state


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_operators_give_the_trees_and_draws_of_the_reference_operators(env_id):
    pop = SHIPPED[env_id]
    trees, data, cap = list(dict.fromkeys(pop.trees))[:30], pop.dataset, MAX_DEPTH[env_id]
    for i, tree in enumerate(trees):
        other = trees[(7 * i + 3) % len(trees)]
        same_draws(
            lambda r: crossover(tree, other, r, max_depth=cap),
            lambda r: reference_crossover(tree, other, r, cap),
            i,
        )
        same_draws(
            lambda r: mutate_random(tree, r, dataset=data, max_depth=cap, env_id=env_id),
            lambda r: reference_mutate_random(tree, r, env_id, data, cap),
            i,
        )
        same_draws(
            lambda r: mutate_rebuild(tree, r, dataset=data, max_depth=cap),
            lambda r: reference_mutate_rebuild(tree, data, r, cap),
            i,
        )
        same_draws(
            lambda r: mutate_remove(tree, r, dataset=data),
            lambda r: reference_mutate_remove(tree, data, r),
            i,
        )


@settings(max_examples=40, deadline=None)
@given(data=st.data(), env_id=st.sampled_from([CARTPOLE, POTHOLE]), seed=st.integers(0, 2**16))
def test_operators_on_random_trees_match_the_reference_operators(data, env_id, seed):
    cap = MAX_DEPTH[env_id]
    a, b = data.draw(random_trees(env_id, cap)), data.draw(random_trees(env_id, cap))
    ds = SHIPPED[env_id].dataset
    same_draws(lambda r: crossover(a, b, r, max_depth=cap), lambda r: reference_crossover(a, b, r, cap), seed)
    same_draws(
        lambda r: mutate_random(a, r, dataset=ds, max_depth=cap, env_id=env_id),
        lambda r: reference_mutate_random(a, r, env_id, ds, cap),
        seed,
    )
    same_draws(
        lambda r: mutate_rebuild(b, r, dataset=ds, max_depth=cap),
        lambda r: reference_mutate_rebuild(b, ds, r, cap),
        seed,
    )
    same_draws(lambda r: mutate_remove(b, r, dataset=ds), lambda r: reference_mutate_remove(b, ds, r), seed)
    assert list(nodes(a)) == list(reference_nodes(a)) and simplify(a) == reference_simplify(a)


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_fit_tree_equals_the_checked_sklearn_fit(env_id):
    full = SHIPPED[env_id].dataset
    rng = np.random.default_rng(0)
    for i in range(40):
        rows = np.sort(rng.choice(len(full), int(rng.integers(2, 1500)), replace=False))
        weights = np.asarray(full.weights)[rows] * (i % 5 != 0)  # every fifth: all weights zero
        ds = Dataset(full.obs[rows], np.asarray(full.actions)[rows], weights)
        depth_, seed = int(rng.integers(1, 7)), int(rng.integers(2**31 - 1))
        assert fit_tree(ds, depth_, seed) == reference_fit_tree(ds, depth_, seed)
    # data sklearn's check would reject still goes through it
    bad = Dataset(np.array([[0.0], [np.inf]]), np.array([0, 1]), np.ones(2))
    with pytest.raises(ValueError, match="infinity"):
        fit_tree(bad, 2, 0)


def test_split_hash_is_the_dataclass_hash_and_pickles_as_before():
    tree = next(t for t in SHIPPED[CARTPOLE].trees if isinstance(t, Split))
    for _, node in nodes(tree):
        if isinstance(node, Split):
            assert hash(node) == hash((node.feature, node.threshold, node.left, node.right))
    # the state `dataclass(slots=True)` pickled: a list of the fields
    assert tree.__getstate__() == [tree.feature, tree.threshold, tree.left, tree.right]
    again = pickle.loads(pickle.dumps(tree))
    assert again == tree and hash(again) == hash(tree)
    # a fresh copy built field by field hashes and compares the same as the original
    copy = Split(tree.feature, tree.threshold, tree.left, tree.right)
    assert copy == tree and hash(copy) == hash(tree) and len({copy, tree}) == 1


def test_simplify_keeps_an_already_simple_tree_as_the_same_object():
    tree = simplify(SHIPPED[CARTPOLE].trees[1])
    assert simplify(tree) is tree


@settings(max_examples=60, deadline=None)
@given(forest=st.lists(random_trees(CARTPOLE), min_size=1, max_size=6), seed=st.integers(0, 2**16))
def test_bound_policy_reads_f_and_c_ordered_obs_the_same(forest, seed):
    rng = np.random.default_rng(seed)
    table = compile_trees(forest)
    rows = rng.integers(len(forest), size=int(rng.integers(1, 40)))
    rows = rows[np.argsort(-table.depths[rows], kind="stable")]  # as the rollouts order them
    obs = (rng.normal(size=(len(rows), 4)) * 1.5).astype(np.float32)
    policy = table.bind(rows, 4)
    expected = table.act(rows, np.ascontiguousarray(obs))
    plain = [act_plain(forest[r], obs[i : i + 1].astype(float))[0] for i, r in enumerate(rows)]
    assert np.array_equal(expected, plain)  # the table descent is the plain one
    for _ in range(2):  # the F-ordered path reuses its buffers
        assert np.array_equal(policy(np.asfortranarray(obs)), expected)
        assert np.array_equal(policy(np.ascontiguousarray(obs)), expected)


def test_sklearns_label_check_is_skipped_only_for_labels_it_surely_accepts():
    ok = np.tile(np.arange(3), 11)  # 33 integer labels in 0..2
    assert dataset_module._plain_labels(ok)
    assert not dataset_module._plain_labels(ok[:31])  # too few to rule out the "mostly distinct" warning
    assert not dataset_module._plain_labels(ok.astype(float))
    assert not dataset_module._plain_labels(np.r_[ok, 16]) and not dataset_module._plain_labels(np.r_[ok, -1])
    X, continuous = np.random.default_rng(0).normal(size=(40, 2)), np.linspace(0.0, 1.0, 40)
    with pytest.raises(ValueError, match="Unknown label type"):  # every other fit is still checked
        DecisionTreeClassifier().fit(X, continuous)
    errors = []
    dataset_module._TRUSTED.on = True  # this thread's fast fit does not lift another thread's check
    try:
        worker = threading.Thread(target=lambda: errors.append(_fit_error(X, continuous)))
        worker.start()
        worker.join()
    finally:
        dataset_module._TRUSTED.on = False
    assert errors == ["Unknown label type"]


def _fit_error(X, y):
    try:
        DecisionTreeClassifier().fit(X, y)
    except ValueError as e:
        return str(e).split(":")[0]
    return None


def test_sklearns_weight_check_is_skipped_only_for_the_fast_fits_own_plain_weights():
    calls = []

    def check(sample_weight, X, *args, **kwargs):
        calls.append(sample_weight)
        return np.asarray(sample_weight, dtype=np.float64)

    checked = dataset_module._trusted_weights(check)
    X, w = np.zeros((4, 2), dtype=np.float32), np.array([0.0, 1.0, 2.0, 0.5])
    assert dataset_module._plain_weights(w)
    assert not dataset_module._plain_weights(np.zeros(4))  # all zero: sklearn raises
    assert not dataset_module._plain_weights(np.array([1.0, -1.0, 2.0, 0.0]))
    assert not dataset_module._plain_weights(np.array([1.0, np.nan, 2.0, 0.0]))
    assert not dataset_module._plain_weights(np.ones(4, dtype=np.float32))
    assert not dataset_module._plain_weights(np.ones(8)[::2])  # not contiguous
    dataset_module._TRUSTED.weights = w
    try:
        assert checked(w, X, dtype=np.float64) is w and calls == []  # the fast fit's own weights
        checked(w.copy(), X, dtype=np.float64)  # another array,
        checked(w, X[:3], dtype=np.float64)  # a different number of rows,
        checked(w, X)  # or another call than the one `fit` makes: checked
        checked(w, X, np.float64)  # as sklearn 1.4 calls it (dtype by position): checked too
        assert len(calls) == 4
        worker = threading.Thread(target=lambda: checked(w, X, dtype=np.float64))
        worker.start()
        worker.join()
        assert len(calls) == 5  # another thread's fit is checked
    finally:
        dataset_module._TRUSTED.weights = None
    assert checked(w, X, dtype=np.float64) is not None and len(calls) == 6  # no fast fit: checked


def test_fit_tree_still_rejects_weights_spoiled_after_the_dataset_was_made():
    rng = np.random.default_rng(1)
    ds = Dataset(rng.normal(size=(40, 2)), rng.integers(0, 2, size=40), rng.uniform(size=40))
    ds.weights[3] = np.nan  # the arrays stay mutable: sklearn's check must still see this
    with pytest.raises(ValueError, match="NaN"):
        fit_tree(ds, 3, 0)
