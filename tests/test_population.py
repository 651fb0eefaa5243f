"""The initial population: size, validity, distinctness, and the shipped files matching the code."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pastel_lite.envs import CARTPOLE, ENV_IDS, MAX_DEPTH, POTHOLE
from pastel_lite.population import (
    MAX_SIZE,
    MIN_SIZE,
    initial_population,
    load_population,
    random_tree,
    shipped_params,
)
from pastel_lite.trees import depth, simplify, validate


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_shipped_population_matches_a_regeneration_from_its_recorded_seed(env_id):
    params = shipped_params(env_id)
    seed = params.pop("seed")
    fresh = initial_population(env_id, np.random.default_rng(seed), **params)
    shipped = load_population(env_id)
    assert fresh.trees == shipped.trees
    for name in ("obs", "actions", "weights"):
        np.testing.assert_array_equal(getattr(fresh.dataset, name), getattr(shipped.dataset, name))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_shipped_population_is_distinct_valid_and_in_range(env_id):
    population = load_population(env_id)
    trees = population.trees
    assert MIN_SIZE <= len(trees) <= MAX_SIZE and len(set(trees)) == len(trees)
    assert all(validate(t, env_id) is t and simplify(t) == t for t in trees)
    assert max(depth(t) for t in trees) == MAX_DEPTH[env_id]
    assert 0 < len(population.dataset) <= 20_000
    assert not population.dataset.obs.flags.writeable  # the cached copy cannot be changed by accident


def test_small_configuration_is_deterministic_and_filled_with_random_trees():
    def make(seed):
        return initial_population(
            POTHOLE, np.random.default_rng(seed), max_depth=2, iterations=2, episodes=2, max_states=200
        )

    a, b = make(3), make(3)
    assert a.trees == b.trees and len(a.trees) == MIN_SIZE  # too few VIPER/CART trees: random fill
    assert len(a.dataset) == 200 and np.array_equal(a.dataset.obs, b.dataset.obs)
    assert all(depth(t) <= 2 for t in a.trees) and len(set(a.trees)) == len(a.trees)
    assert make(4).trees != a.trees


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(ENV_IDS), st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_random_trees_are_valid_within_the_cap_and_use_the_given_range(env_id, cap, seed):
    dim = 4 if env_id == CARTPOLE else 1
    low, high = -np.arange(1.0, dim + 1), np.arange(1.0, dim + 1)
    tree = random_tree(env_id, cap, low, high, np.random.default_rng(seed))
    assert validate(tree, env_id, max_depth=cap) is tree and depth(tree) >= 1
    stack = [tree]
    while stack:
        node = stack.pop()
        if hasattr(node, "threshold"):
            assert low[node.feature] <= node.threshold <= high[node.feature]
            stack += [node.left, node.right]


def test_bad_inputs_give_clear_errors(tmp_path):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown env id 'Acrobot-v1'"):
        initial_population("Acrobot-v1", rng)
    with pytest.raises(ValueError, match="max_depth must be in 1..6"):
        initial_population(CARTPOLE, rng, max_depth=0)
    with pytest.raises(ValueError, match="n_random must be in 0..30"):
        initial_population(POTHOLE, rng, n_random=31)
    with pytest.raises(ValueError, match="no population file .*CartPole-v1.json.*make_populations.py"):
        load_population(CARTPOLE, tmp_path)
    with pytest.raises(ValueError, match="unknown env id"):
        load_population("Acrobot-v1")
