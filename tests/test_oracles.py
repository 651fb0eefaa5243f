"""Oracles: the CartPole controller and its look-ahead Q, the PotholeWorld value-iteration oracle."""

import gymnasium
import numpy as np
import pytest

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.oracles import CARTPOLE_HORIZON, cartpole_linearisation, cartpole_lqr_gains, get_oracle
from pastel_lite.rollout import rollout_policy

THETA_LIMIT = 12 * 2 * np.pi / 360


def test_linearisation_matches_gymnasium_step_by_finite_differences():
    env = gymnasium.make_vec(CARTPOLE, num_envs=9, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    eps = 1e-6
    states = np.zeros((9, 4))
    states[1:5] = eps * np.eye(4)
    env.unwrapped.state = states.T.copy()
    env.step(np.ones(9, dtype=np.int64))  # right push, f = +10 N
    after = env.unwrapped.state.T
    ad, bd = cartpole_linearisation()
    np.testing.assert_allclose((after[1:5] - after[0]).T / eps, ad, atol=1e-4)
    np.testing.assert_allclose(after[0], 10 * bd[:, 0], atol=1e-9)


def test_lqr_gains_are_the_documented_controller():
    k = cartpole_lqr_gains()
    np.testing.assert_allclose(k, [0.0297, 0.0697, 1.0, 0.2563], atol=1e-4)
    assert np.all(cartpole_lqr_gains(action_cost=10.0)[[0, 1]] < k[[0, 1]])  # pricier force: less cart care


@pytest.mark.parametrize(
    "env_id, n_actions, obs",
    [
        (CARTPOLE, 2, np.array([[0.0, 0.0, 0.01, 0.0], [0.1, -0.2, -0.05, 0.3], [1.0, 0.5, 0.15, 1.0]])),
        (POTHOLE, 3, np.array([[0.0], [7.3], [49.9]])),
    ],
)
def test_q_values_and_actions_have_batched_shapes(env_id, n_actions, obs):
    oracle = get_oracle(env_id)
    assert oracle.q_values(obs).shape == (len(obs), n_actions)
    assert oracle.act(obs).shape == (len(obs),) and oracle.act(obs).dtype == np.int64
    assert oracle.q_values(obs[:0]).shape == (0, n_actions)


def _single_env_q(state: np.ndarray, action: int) -> float:
    """Independent reference: the look-ahead in gymnasium's single (non-vector) CartPole env."""
    env = gymnasium.make(CARTPOLE).unwrapped
    env.reset(seed=0)
    env.state = state.astype(float).copy()
    oracle, total = get_oracle(CARTPOLE), 0.0
    for _ in range(CARTPOLE_HORIZON + 1):
        obs, reward, terminated, _, _ = env.step(action)
        total += reward
        if terminated:
            return total
        action = int(oracle.act(obs[None])[0])
    x, _, theta, _ = env.state
    return total + float(np.clip(1 - max(abs(x) / 2.4, abs(theta) / THETA_LIMIT), 0, 1))


def test_cartpole_q_matches_a_single_env_reference():
    states = np.random.default_rng(1).uniform([-2, -1, -0.2, -1.5], [2, 1, 0.2, 1.5], (5, 4))
    q = get_oracle(CARTPOLE).q_values(states)
    ref = np.array([[_single_env_q(s, a) for a in range(2)] for s in states])
    np.testing.assert_allclose(q, ref, rtol=1e-6)
    assert np.all((q >= 1) & (q <= CARTPOLE_HORIZON + 2))


def test_cartpole_q_prefers_pushing_under_a_falling_pole():
    falling_right = np.array([[0.0, 0.0, 0.12, 1.0]])
    q = get_oracle(CARTPOLE).q_values(falling_right)[0]
    assert q[1] > q[0] and q[0] < CARTPOLE_HORIZON  # pushing left lets it fall within the horizon


def test_cartpole_oracle_balances():
    rollouts, _ = rollout_policy(get_oracle(CARTPOLE).act, CARTPOLE, 20, seed=123)
    assert rollouts.returns.mean() >= 495


def test_pothole_oracle_is_the_value_iteration_optimum():
    oracle = get_oracle(POTHOLE)
    rollouts, _ = rollout_policy(oracle.act, POTHOLE, 100, seed=0)
    start = oracle.solution.start_value
    assert abs(rollouts.returns.mean() - start) <= 0.01 * start
    obs = np.linspace(0, 50, 101)[:, None]
    np.testing.assert_array_equal(oracle.q_values(obs), oracle.solution.q_at(obs))
    np.testing.assert_array_equal(oracle.act(obs), oracle.q_values(obs).argmax(axis=1))


def test_get_oracle_caches_per_env_and_rejects_unknown_ids():
    assert get_oracle(CARTPOLE) is get_oracle(CARTPOLE)
    with pytest.raises(ValueError, match="unknown env id 'MountainCar-v0'.*CartPole-v1"):
        get_oracle("MountainCar-v0")
