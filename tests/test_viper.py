"""VIPER: the labelled dataset, Q-DAgger's order, determinism, and the best-by-return answer."""

import numpy as np
import pytest

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.oracles import get_oracle
from pastel_lite.rollout import episode_returns, rollout_policy
from pastel_lite.trees import Leaf, Split, depth, validate
from pastel_lite.viper import Dataset, best_by_return, label, viper, viper_depths


def _dataset(n: int, value: float = 0.0) -> Dataset:
    return Dataset(np.full((n, 1), value), np.zeros(n, dtype=np.int64), np.ones(n))


def test_dataset_checks_shapes_and_weights():
    with pytest.raises(ValueError, match=r"need obs \(n, obs_dim\).*\(3, 1\), \(2,\) and \(3,\)"):
        Dataset(np.zeros((3, 1)), np.zeros(2), np.ones(3))
    with pytest.raises(ValueError, match="non-negative"):
        Dataset(np.zeros((2, 1)), np.zeros(2), np.array([1.0, -0.5]))


def test_dataset_concat_and_subsample():
    both = _dataset(3, 1.0).concat(_dataset(2, 2.0))
    assert len(both) == 5 and both.obs[:, 0].tolist() == [1, 1, 1, 2, 2]
    rng = np.random.default_rng(0)
    assert both.subsample(10, rng) is both
    small = both.subsample(3, rng)
    assert len(small) == 3 and np.all(np.diff(small.obs[:, 0]) >= 0)  # rows keep their order


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_viper_labels_with_oracle_actions_and_q_gap_weights(env_id):
    result = viper(env_id, 2, np.random.default_rng(0), iterations=3, episodes=2)
    oracle, data = get_oracle(env_id), result.dataset
    q = oracle.q_values(data.obs)
    np.testing.assert_allclose(data.weights, q.max(axis=1) - q.min(axis=1))
    np.testing.assert_array_equal(data.actions, oracle.act(data.obs))
    assert len(result.trees) == 3
    assert all(validate(t, env_id, max_depth=2) is t for t in result.trees)


def test_viper_first_iteration_rolls_out_the_oracle():
    rng = np.random.default_rng(5)
    first_seed = int(np.random.default_rng(5).integers(2**31 - 1))
    result = viper(POTHOLE, 1, rng, iterations=2, episodes=3)
    _, states = rollout_policy(get_oracle(POTHOLE).act, POTHOLE, 3, seed=first_seed, record_states=True)
    np.testing.assert_array_equal(result.dataset.obs[: len(states)], states)
    assert len(result.dataset) > len(states)  # iteration 2 added the tree's own states


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_viper_is_deterministic_given_the_rng(env_id):
    runs = [viper(env_id, 3, np.random.default_rng(7), iterations=3, episodes=2) for _ in range(2)]
    assert runs[0].trees == runs[1].trees
    np.testing.assert_array_equal(runs[0].dataset.obs, runs[1].dataset.obs)
    other = viper(env_id, 3, np.random.default_rng(8), iterations=3, episodes=2)
    assert not np.array_equal(other.dataset.obs[:50], runs[0].dataset.obs[:50])


def test_viper_rejects_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"max_depth must be in 1..6 for CartPole-v1, got \[7\]"):
        viper(CARTPOLE, 7, rng)
    with pytest.raises(ValueError, match="iterations >= 1"):
        viper(CARTPOLE, 2, rng, iterations=0)
    with pytest.raises(ValueError, match="unknown env id"):
        viper("Pong-v5", 2, rng)


def test_best_by_return_picks_the_highest_mean_return():
    balancer = Split(3, 0.0, Leaf(0), Leaf(1))  # push toward the pole's angular velocity
    trees = [Leaf(0), balancer, Leaf(1)]
    assert best_by_return(trees, CARTPOLE, n_episodes=5) == balancer
    means = [episode_returns(t, CARTPOLE, 5).mean() for t in trees]
    assert int(np.argmax(means)) == 1
    assert best_by_return([Leaf(0), Leaf(0)], CARTPOLE, n_episodes=2) == Leaf(0)
    with pytest.raises(ValueError, match="at least one tree"):
        best_by_return([], CARTPOLE)


def test_viper_reaches_the_targets_on_fresh_episodes():
    rng = np.random.default_rng(0)
    cart = [t for run in viper_depths(CARTPOLE, [1, 2, 3, 4], rng) for t in run.trees]
    best = best_by_return(cart, CARTPOLE, n_episodes=100)
    assert depth(best) <= 4 and episode_returns(best, CARTPOLE, 100, seed=10_000).mean() >= 475
    pothole = [t for run in viper_depths(POTHOLE, [2, 4], rng) for t in run.trees]
    best = best_by_return(pothole, POTHOLE, n_episodes=50)
    oracle = rollout_policy(get_oracle(POTHOLE).act, POTHOLE, 50, seed=10_000)[0].returns.mean()
    assert episode_returns(best, POTHOLE, 50, seed=10_000).mean() >= 0.9 * oracle


def test_lockstep_runs_keep_their_own_depths_and_episodes():
    runs = viper_depths(POTHOLE, [1, 3], np.random.default_rng(0), iterations=2, episodes=3)
    assert [len(r.trees) for r in runs] == [2, 2]
    assert all(depth(t) <= 1 for t in runs[0].trees) and all(depth(t) <= 3 for t in runs[1].trees)
    assert not np.array_equal(runs[0].dataset.obs[:20], runs[1].dataset.obs[:20])  # own episodes


def test_states_per_iteration_caps_the_new_states():
    result = viper(CARTPOLE, 2, np.random.default_rng(0), iterations=2, episodes=2, states_per_iteration=50)
    assert len(result.dataset) == 100


def test_label_of_no_states_is_empty():
    data = label(np.zeros((0, 1)), get_oracle(POTHOLE))
    assert len(data) == 0 and data.weights.shape == (0,)


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_lockstep_with_one_generator_per_depth_equals_one_viper_per_depth(env_id):
    """The fast path (`viper_depths` with `rngs`) must return exactly the plain runs of `viper`."""
    depths, seeds = [1, 3, 4], [11, 12, 13]
    kw = dict(iterations=3, episodes=3, states_per_iteration=200)
    rngs = [np.random.default_rng(s) for s in seeds]
    lockstep = viper_depths(env_id, depths, rngs=rngs, **kw)
    for run, d, s in zip(lockstep, depths, seeds):
        alone = viper(env_id, d, np.random.default_rng(s), **kw)
        assert run.trees == alone.trees
        for name in ("obs", "actions", "weights"):
            np.testing.assert_array_equal(getattr(run.dataset, name), getattr(alone.dataset, name))
    # each generator advanced exactly as its own run's did
    assert [r.integers(2**31) for r in rngs] == [
        _after_viper(env_id, d, s, kw).integers(2**31) for d, s in zip(depths, seeds)
    ]


def _after_viper(env_id, depth, seed, kw):
    rng = np.random.default_rng(seed)
    viper(env_id, depth, rng, **kw)
    return rng


def test_shared_generator_form_draws_one_rollout_seed_per_iteration():
    """With one `rng`, run j's episodes continue after run j - 1's (the shipped populations' form)."""
    first_seed = int(np.random.default_rng(4).integers(2**31 - 1))
    runs = viper_depths(POTHOLE, [1, 2], np.random.default_rng(4), iterations=1, episodes=3)
    oracle = get_oracle(POTHOLE).act
    for j, run in enumerate(runs):
        _, states = rollout_policy(oracle, POTHOLE, 3, seed=first_seed + 3 * j, record_states=True)
        np.testing.assert_array_equal(run.dataset.obs, states)


def test_viper_depths_needs_exactly_one_way_to_draw():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="either rng .* or rngs"):
        viper_depths(POTHOLE, [1, 2])
    with pytest.raises(ValueError, match="either rng .* or rngs"):
        viper_depths(POTHOLE, [1, 2], rng, rngs=[rng, rng])
    with pytest.raises(ValueError, match="one generator per depth: got 1 for 2 depths"):
        viper_depths(POTHOLE, [1, 2], rngs=[rng])
