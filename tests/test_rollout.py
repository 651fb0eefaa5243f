"""Batched rollouts: determinism, common random numbers, agreement with gymnasium's single env."""

import gymnasium
import numpy as np
import pytest

import pastel_lite._cartpole_engine as engine
import pastel_lite.rollout as rollout
import pastel_lite.vector_rows as vector_rows
from pastel_lite.pothole import LENGTH, RETURN_TOP, oracle_tree, value_iteration
from pastel_lite.rollout import episode_returns, rollout_policy, rollout_trees
from pastel_lite.trees import Leaf, Split, act

CART, POT = "CartPole-v1", "PotholeWorld-v0"
BALANCER = Split(2, 0.0, Split(3, 0.5, Leaf(0), Leaf(1)), Split(3, -0.5, Leaf(0), Leaf(1)))
WOBBLY = Split(3, 0.0, Leaf(0), Leaf(1))  # mean return ~200, lengths vary a lot


def gym_loop(tree, env_id, seeds):
    """Reference: one episode at a time through `gymnasium.make`."""
    env = gymnasium.make(env_id)
    returns = []
    for s in seeds:
        obs, _ = env.reset(seed=int(s))
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(act(tree, obs[None])[0]))
            total, done = total + reward, terminated or truncated
        returns.append(total)
    return np.array(returns)


@pytest.mark.parametrize("env_id, trees", [(CART, [WOBBLY, Leaf(1)]), (POT, [Leaf(0), oracle_tree()])])
def test_rollouts_are_deterministic_and_shaped(env_id, trees):
    a, b = rollout_trees(trees, env_id, 6, seed=3), rollout_trees(trees, env_id, 6, seed=3)
    np.testing.assert_array_equal(a.returns, b.returns)
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert a.returns.shape == a.lengths.shape == (2, 6)
    assert not np.array_equal(a.returns, rollout_trees(trees, env_id, 6, seed=4).returns)


def test_cartpole_episodes_equal_gymnasium_single_env_with_the_same_seeds():
    seeds = 10 + np.arange(12)
    reference = gym_loop(WOBBLY, CART, seeds)
    np.testing.assert_array_equal(episode_returns(WOBBLY, CART, 12, seed=10), reference)


def test_cartpole_mean_return_agrees_with_gymnasium_in_distribution():
    batched = episode_returns(WOBBLY, CART, 200, seed=0)
    plain = gym_loop(WOBBLY, CART, 50_000 + np.arange(100))  # independent episodes
    se = np.sqrt(batched.var(ddof=1) / 200 + plain.var(ddof=1) / 100)
    assert abs(batched.mean() - plain.mean()) < 3 * se


def test_pothole_episodes_equal_single_env_with_the_same_seeds():
    tree = oracle_tree()
    reference = gym_loop(tree, POT, 5 + np.arange(8))
    np.testing.assert_allclose(episode_returns(tree, POT, 8, seed=5), reference)


def test_common_random_numbers_across_trees():
    left, right = (lambda obs: np.zeros(len(obs), int)), (lambda obs: np.ones(len(obs), int))
    ran_left, first = rollout_policy(left, CART, 5, seed=2, record_states=True)
    ran_right, second = rollout_policy(right, CART, 5, seed=2, record_states=True)
    # states are grouped by episode, so each episode's first state sits at a cumulative length
    first_left = first[np.r_[0, np.cumsum(ran_left.lengths[0])[:-1]]]
    first_right = second[np.r_[0, np.cumsum(ran_right.lengths[0])[:-1]]]
    np.testing.assert_array_equal(first_left, first_right)
    starts = [gymnasium.make(CART).reset(seed=2 + i)[0] for i in range(5)]
    np.testing.assert_array_equal(first_left, np.array(starts))
    lanes = rollout_trees([Leaf(0), Leaf(2), oracle_tree()], POT, 10, seed=1)
    assert (lanes.lengths == lanes.lengths[0]).all(), "same moves u in every tree's episode i"


def test_first_episode_continues_the_episode_sequence():
    whole = rollout_trees([WOBBLY, BALANCER], CART, 8, seed=1)
    tail = rollout_trees([WOBBLY, BALANCER], CART, 3, seed=1, first_episode=5)
    np.testing.assert_array_equal(tail.returns, whole.returns[:, 5:])


@pytest.mark.parametrize(
    "env_id, trees", [(CART, [WOBBLY, BALANCER, Leaf(0)]), (POT, [Leaf(1), oracle_tree()])]
)
def test_chunking_does_not_change_results(env_id, trees, monkeypatch):
    whole = rollout_trees(trees, env_id, 7)
    monkeypatch.setattr(vector_rows, "MAX_ROWS", 4)
    chunked = rollout_trees(trees, env_id, 7)
    np.testing.assert_array_equal(whole.returns, chunked.returns)
    np.testing.assert_array_equal(whole.lengths, chunked.lengths)


def test_ended_rows_contribute_nothing():
    result, states = rollout_policy(lambda obs: act(WOBBLY, obs), CART, 16, record_states=True)
    np.testing.assert_array_equal(result.returns, result.lengths)  # CartPole pays 1 per live step
    assert len(states) == result.lengths.sum() and result.lengths.min() < result.lengths.max()
    short = rollout_trees([Leaf(0)], CART, 16)
    assert short.lengths.max() < 30, "a leaf falls fast; later autoreset steps are not counted"


def test_pothole_lane_statistics():
    result = rollout_trees([Leaf(0), Leaf(2), oracle_tree()], POT, 20)
    np.testing.assert_allclose(result.lane_distance.sum(axis=-1), LENGTH)
    np.testing.assert_array_equal(result.lane_changes[:2], 0)
    np.testing.assert_array_equal(result.lane_changes[2], 10)  # 11 lane runs, each wider than 1.5
    np.testing.assert_allclose(result.lane_distance[1, :, 2], LENGTH)
    assert rollout_trees([Leaf(0)], CART, 2).lane_changes is None


def test_rollout_policy_of_the_value_iteration_oracle():
    result, states = rollout_policy(value_iteration().act, POT, 200, seed=0, record_states=True)
    assert result.returns.shape == (1, 200) and states.shape == (result.lengths.sum(), 1)
    se = result.returns.std() / np.sqrt(200)
    assert abs(result.returns.mean() - RETURN_TOP) < 4 * se


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="unknown env id"):
        rollout_trees([Leaf(0)], "MountainCar-v0", 2)
    with pytest.raises(ValueError, match="tree 1 is not a valid CartPole-v1 policy.*action 2"):
        rollout_trees([Leaf(0), Leaf(2)], CART, 2)
    with pytest.raises(ValueError, match="feature 3"):
        episode_returns(Split(3, 0.0, Leaf(0), Leaf(1)), POT, 2)
    with pytest.raises(ValueError, match="n_episodes must be a positive int"):
        episode_returns(Leaf(0), CART, 0)
    with pytest.raises(ValueError, match="at least one tree"):
        rollout_trees([], CART, 2)
    with pytest.raises(ValueError, match="policy must be callable"):
        rollout_policy("left", CART, 2)


def test_recorded_states_are_each_episodes_observations_in_order():
    result, states = rollout_policy(lambda obs: act(WOBBLY, obs), CART, 6, seed=3, record_states=True)
    bounds = np.cumsum(result.lengths[0])[:-1]
    for i, episode in enumerate(np.split(states, bounds)):
        env = gymnasium.make(CART)
        obs, _ = env.reset(seed=3 + i)
        for expected in episode:
            np.testing.assert_array_equal(expected, obs)
            obs, *_ = env.step(int(act(WOBBLY, obs[None])[0]))


def test_compacting_ended_rows_does_not_change_results(monkeypatch):
    trees = [Leaf(0), WOBBLY, BALANCER]  # short, medium and full-length episodes
    sizes = []
    compact = engine.compact
    monkeypatch.setattr(engine, "compact", lambda env, slots: sizes.append(len(slots)) or compact(env, slots))
    compacted, states = rollout_policy(lambda obs: act(WOBBLY, obs), CART, 150, seed=4, record_states=True)
    by_tree = rollout_trees(trees, CART, 40, seed=4)
    assert sizes and all(s % 8 == 0 for s in sizes), "compacted into padded envs"
    monkeypatch.setattr(vector_rows, "COMPACT_BELOW", 0.0)  # never compact
    plain, plain_states = rollout_policy(lambda obs: act(WOBBLY, obs), CART, 150, seed=4, record_states=True)
    np.testing.assert_array_equal(compacted.lengths, plain.lengths)
    np.testing.assert_array_equal(states, plain_states)
    plain = rollout_trees(trees, CART, 40, seed=4)
    np.testing.assert_array_equal(by_tree.returns, plain.returns)
    np.testing.assert_array_equal(by_tree.lengths, plain.lengths)


def test_size_classes_cover_the_live_rows_with_little_padding():
    for k in range(1, 5000):
        size = vector_rows._size_class(k)
        assert size >= max(k, 32) and (k <= 32 or size - k < k / 4)
    assert len({vector_rows._size_class(k) for k in range(33, 4097)}) <= 8 * 7  # sizes recur


def test_pooled_envs_do_not_change_results(monkeypatch):
    trees = [Leaf(0), WOBBLY, BALANCER]
    first = rollout_trees(trees, CART, 40, seed=2)  # leaves envs in the pool, mid-autoreset
    again = rollout_trees(trees, CART, 40, seed=2)
    monkeypatch.setattr(engine, "_POOL", type(engine._POOL)())  # an empty pool: fresh envs
    fresh = rollout_trees(trees, CART, 40, seed=2)
    for other in (again, fresh):
        np.testing.assert_array_equal(first.lengths, other.lengths)
        np.testing.assert_array_equal(first.returns, other.returns)


def test_rollouts_on_two_threads_equal_sequential_ones():
    from concurrent.futures import ThreadPoolExecutor

    jobs = [([WOBBLY, Leaf(1)], 64, 0), ([BALANCER, WOBBLY], 48, 5)] * 3
    expected = [rollout_trees(t, CART, n, seed=s).lengths for t, n, s in jobs]
    with ThreadPoolExecutor(2) as pool:
        got = list(pool.map(lambda job: rollout_trees(job[0], CART, job[1], seed=job[2]).lengths, jobs))
    for e, g in zip(expected, got):
        np.testing.assert_array_equal(e, g)


@pytest.mark.parametrize(
    "env_id, trees", [(CART, [WOBBLY, Leaf(1), BALANCER]), (POT, [Leaf(0), oracle_tree(), Leaf(2)])]
)
def test_watched_rollout_stops_named_episodes_and_leaves_the_others_alone(env_id, trees):
    n_ep = 6
    plain = rollout_trees(trees, env_id, n_ep, seed=2, first_episode=3)
    seen = {}

    def watch(tree, episode, returns):
        for t, e, r in zip(tree, episode, returns):
            assert (t, e) not in seen  # each episode is reported once, when it ends
            seen[t, e] = r
        # once tree k's episode 0 ends, stop its episodes 3.. (those still running stop at once)
        ended_first = tree[episode == 0]
        return (ended_first[:, None] * n_ep + np.arange(3, n_ep)).ravel() if len(ended_first) else None

    out, stopped = rollout.rollout_trees_watched(trees, env_id, n_ep, seed=2, first_episode=3, watch=watch)
    assert stopped.shape == (len(trees), n_ep) and stopped[:, 3:].all() and not stopped[:, :3].any()
    np.testing.assert_array_equal(out.returns[:, :3], plain.returns[:, :3])
    np.testing.assert_array_equal(out.lengths[:, :3], plain.lengths[:, :3])
    # a stopped episode took no more steps than the full one, and no fewer than episode 0's
    assert (out.lengths[:, 3:] <= plain.lengths[:, 3:]).all()
    assert (out.lengths[:, 3:] >= np.minimum(plain.lengths[:, :1], plain.lengths[:, 3:])).all()
    for (t, e), r in seen.items():
        assert r == plain.returns[t, e]
    assert {(t, e) for t in range(len(trees)) for e in range(3)} <= set(seen)


def test_fast_engine_steps_exactly_as_gymnasiums_own_envs():
    assert engine.FAST, "gymnasium 1.x is installed: the fast engine must be on"
    seeds = 3 + np.arange(40)
    fast, fast_obs = engine.start(seeds)
    plain = gymnasium.make_vec(CART, num_envs=len(seeds), vectorization_mode="sync")  # a CartPoleEnv per row
    plain_obs, _ = plain.reset(seed=[int(s) for s in seeds])
    np.testing.assert_array_equal(fast_obs, plain_obs)
    actions_rng = np.random.default_rng(0)
    alive = np.ones(len(seeds), dtype=bool)  # rows still in their first episode (autoresets differ)
    for _ in range(120):  # long enough for most rows to end
        actions = actions_rng.integers(2, size=len(seeds))
        got, want = fast.step(actions), plain.step(actions)
        for mine, theirs in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(np.asarray(mine)[alive], np.asarray(theirs)[alive])
        alive &= ~(want[2] | want[3])
    assert not alive.all()
    engine.release(fast)
    states = np.random.default_rng(1).uniform(-0.1, 0.1, (6, 4))
    at = engine.at_states(states)
    np.testing.assert_array_equal(engine.state_of(at), states.T)
    vec = gymnasium.make_vec(CART, num_envs=6, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    vec.unwrapped.state = states.T.copy()
    np.testing.assert_array_equal(at.step(np.ones(6, int))[0], vec.step(np.ones(6, int))[0])


@pytest.mark.parametrize("tree", [WOBBLY, BALANCER, Leaf(0)])
def test_plain_path_gives_the_episodes_of_the_fast_engine(tree, monkeypatch):
    fast = rollout_trees([tree, WOBBLY], CART, 24, seed=7)
    fast_states = rollout_policy(lambda obs: act(tree, obs), CART, 10, seed=2, record_states=True)
    monkeypatch.setattr(engine, "FAST", False)  # as on an untested gymnasium
    plain = rollout_trees([tree, WOBBLY], CART, 24, seed=7)
    np.testing.assert_array_equal(fast.lengths, plain.lengths)
    np.testing.assert_array_equal(fast.returns, plain.returns)
    plain_states = rollout_policy(lambda obs: act(tree, obs), CART, 10, seed=2, record_states=True)
    np.testing.assert_array_equal(fast_states[1], plain_states[1])
    from pastel_lite.oracles import get_oracle

    obs = np.random.default_rng(3).uniform(-0.1, 0.1, (8, 4))
    plain_q = get_oracle(CART).q_values(obs)
    monkeypatch.setattr(engine, "FAST", True)
    np.testing.assert_allclose(get_oracle(CART).q_values(obs), plain_q, rtol=1e-12)


@pytest.mark.parametrize("env_id", [CART, "PotholeWorld-v0"])
def test_a_callable_policys_actions_are_checked_every_step(env_id):
    n_actions = 2 if env_id == CART else 3
    for bad in (lambda obs: np.full(len(obs), n_actions), lambda obs: np.full(len(obs), -1), lambda obs: [0]):
        with pytest.raises(ValueError, match=f"one action in 0..{n_actions - 1} per observation row"):
            rollout_policy(bad, env_id, 3)
    with pytest.raises(ValueError, match="one action in"):
        vector_rows.rollout_rows(lambda obs, rows: np.full(len(obs), 7), env_id, np.arange(2))
