"""Feature maps: formulas on telling trees, range [0, 1], batch = single, real trade-offs."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pastel_lite.envs import ACTION_NAMES, MAX_DEPTH, OBS_NAMES
from pastel_lite.features import (
    FEATURE_NAMES,
    cart_focus,
    feature_matrix,
    features_from_means,
    features_from_rollouts,
    tree_features,
)
from pastel_lite.pothole import RETURN_BOTTOM, RETURN_TOP, oracle_tree
from pastel_lite.rollout import rollout_trees
from pastel_lite.trees import Leaf, Split, depth, split_features

CART, POT = "CartPole-v1", "PotholeWorld-v0"
BALANCER = Split(2, 0.0, Split(3, 0.5, Leaf(0), Leaf(1)), Split(3, -0.5, Leaf(0), Leaf(1)))
CART_ONLY = Split(1, 0.0, Split(0, 0.0, Leaf(0), Leaf(1)), Leaf(0))


def trees_for(env_id):
    obs_dim, n_actions = len(OBS_NAMES[env_id]), len(ACTION_NAMES[env_id])
    leaf = st.builds(Leaf, st.integers(0, n_actions - 1))
    return st.recursive(
        leaf,
        lambda sub: st.builds(Split, st.integers(0, obs_dim - 1), st.floats(-2.0, 50.0), sub, sub),
        max_leaves=12,
    ).filter(lambda t: depth(t) <= MAX_DEPTH[env_id])


def test_names():
    assert FEATURE_NAMES[CART] == ("return", "simplicity", "cart_focus", "coverage")
    assert FEATURE_NAMES[POT] == ("return", "simplicity", "steadiness", "slow_lane_share")
    assert OBS_NAMES[CART] == ("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity")
    assert len(ACTION_NAMES[POT]) == 3


def test_cartpole_features_of_telling_trees():
    leaf, balancer, cart_only = feature_matrix([Leaf(0), BALANCER, CART_ONLY], CART, n_episodes=8)
    lengths = rollout_trees([Leaf(0)], CART, 8).lengths
    np.testing.assert_allclose(leaf, [lengths.mean() / 500, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(balancer, [1.0, 1 - 3 / 63, 0.0, 0.5])
    np.testing.assert_allclose(cart_only[1:], [1 - 2 / 63, 1.0, 0.5])


def test_pothole_features_of_telling_trees():
    lane0, lane1, oracle = feature_matrix([Leaf(0), Leaf(1), oracle_tree()], POT, n_episodes=16)
    np.testing.assert_allclose(lane0[1:], [1.0, 1.0, 0.0])
    np.testing.assert_allclose(lane1[1:], [1.0, 1.0, 1.0])
    assert oracle[0] > 0.97 and lane0[0] < 0.9 and lane1[0] < lane0[0]
    np.testing.assert_allclose(oracle[1:3], [1 - 10 / 63, 1 / 11])  # 11 leaves, 10 lane changes
    assert 0.2 < oracle[3] < 0.4


@pytest.mark.parametrize("env_id", [CART, POT])
@settings(max_examples=15, deadline=None)
@given(data=st.data())
def test_features_are_in_unit_interval_and_batch_equals_single(env_id, data):
    trees = data.draw(st.lists(trees_for(env_id), min_size=1, max_size=4))
    F = feature_matrix(trees, env_id, n_episodes=3, seed=7)
    assert F.shape == (len(trees), 4) and np.all((F >= 0) & (F <= 1))
    np.testing.assert_array_equal(F[0], tree_features(trees[0], env_id, n_episodes=3, seed=7))


@pytest.mark.parametrize(
    "env_id, trees",
    [(CART, [Leaf(0), BALANCER, CART_ONLY]), (POT, [Leaf(0), Leaf(1), oracle_tree()])],
)
def test_features_trade_off(env_id, trees):
    F = feature_matrix(trees, env_id, n_episodes=8)
    best = F.max(axis=0)
    assert not any(np.all(f == best) for f in F), "no tree is best at everything"
    assert np.all(F.min(axis=0) < best), "every feature separates some trees"


def test_return_rescaling_for_pothole():
    F = features_from_means(
        [Leaf(0)] * 3, POT, np.array([RETURN_BOTTOM - 1, (RETURN_TOP + RETURN_BOTTOM) / 2, 99.0]),
        mean_lane_changes=np.zeros(3), slow_share=np.zeros(3),
    )  # fmt: skip
    np.testing.assert_allclose(F[:, 0], [0.0, 0.5, 1.0])


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="need mean_lane_changes and slow_share"):
        features_from_means([Leaf(0)], POT, np.array([10.0]))
    with pytest.raises(ValueError, match=r"mean_return must have shape \(2,\)"):
        features_from_means([Leaf(0), Leaf(1)], CART, np.array([10.0]))
    with pytest.raises(ValueError, match="unknown env id"):
        tree_features(Leaf(0), "Pong-v5")
    with pytest.raises(ValueError, match="rollouts hold 1 policies for 2 trees"):
        features_from_rollouts([Leaf(0), Leaf(1)], rollout_trees([Leaf(0)], CART, 2), CART)


def test_all_names_only_what_features_defines():
    import pastel_lite.envs as envs
    import pastel_lite.features as features

    assert set(features.__all__).isdisjoint(vars(envs))
    for name in features.__all__:
        value = getattr(features, name)
        assert getattr(value, "__module__", "pastel_lite.features") == "pastel_lite.features", name


@settings(max_examples=200, deadline=None)
@given(trees_for(CART))
def test_cart_focus_is_the_share_of_cart_splits(tree):
    """The counted share equals numpy's mean of the cart-split indicator, to the last bit."""
    used = split_features(tree)
    expected = float(np.isin(used, (0, 1)).mean()) if used else 0.0
    assert cart_focus(tree) == expected and isinstance(cart_focus(tree), float)
