"""PotholeWorld-v0: env contract, vector env = single env, the layout's properties (docs/DESIGN.md)."""

import importlib

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings, strategies as st

import pastel_lite.pothole as pothole
from pastel_lite.pothole import (
    POTHOLES,
    RETURN_BOTTOM,
    RETURN_TOP,
    PotholeWorldEnv,
    PotholeWorldVectorEnv,
    expected_returns,
    hit_probability,
    oracle_tree,
    pothole_step,
    value_iteration,
)
from pastel_lite.rollout import rollout_trees
from pastel_lite.trees import Leaf, Split, act, compile_trees, depth, leaf_actions

POT = "PotholeWorld-v0"


def tree_policy(tree):
    return lambda obs: act(tree, obs)


def test_check_env_passes_with_and_without_rendering():
    check_env(gymnasium.make(POT).unwrapped, skip_render_check=False)
    check_env(gymnasium.make(POT, render_mode="rgb_array").unwrapped, skip_render_check=False)


def test_registration_is_idempotent_and_has_vector_entry_point():
    importlib.reload(pothole)
    spec = gymnasium.spec(POT)
    assert spec.max_episode_steps == 200
    assert spec.vector_entry_point == "pastel_lite.pothole:PotholeWorldVectorEnv"
    env = gymnasium.make_vec(POT, num_envs=3, vectorization_mode="vector_entry_point")
    assert type(env).__name__ == "PotholeWorldVectorEnv" and env.num_envs == 3


def run_single(seed, actions):
    env = PotholeWorldEnv()
    obs, _ = env.reset(seed=seed)
    out = [obs[0]]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(int(a))
        out += [obs[0], reward]
        if terminated:
            break
    return np.array(out)


def test_reset_seed_is_deterministic():
    actions = np.random.default_rng(0).integers(0, 3, 120)
    np.testing.assert_array_equal(run_single(7, actions), run_single(7, actions))
    assert not np.array_equal(run_single(7, actions), run_single(8, actions))


def test_vector_env_matches_single_env_step_for_step():
    rng = np.random.default_rng(1)
    seeds = np.array([3, 4, 3, 9])
    actions = rng.integers(0, 3, (120, len(seeds)))
    venv = PotholeWorldVectorEnv(num_envs=len(seeds))
    vx, _ = venv.reset(seed=0, options={"seeds": seeds})
    singles = [PotholeWorldEnv() for _ in seeds]
    sx = [env.reset(seed=int(s))[0] for env, s in zip(singles, seeds)]
    done = np.zeros(len(seeds), dtype=bool)
    for t in range(actions.shape[0]):
        np.testing.assert_array_equal(vx[~done, 0], np.array(sx)[~done, 0])
        vx, vr, vterm, _, _ = venv.step(actions[t])
        for r, env in enumerate(singles):
            if not done[r]:
                sx[r], reward, term, _, _ = env.step(int(actions[t, r]))
                assert vr[r] == reward and vterm[r] == term
        done |= vterm
    assert done.all()


def test_vector_env_autoresets_on_the_next_step():
    venv = PotholeWorldVectorEnv(num_envs=2)
    venv.reset(seed=0)
    for _ in range(200):
        obs, reward, terminated, _, _ = venv.step(np.zeros(2, dtype=np.int64))
        if terminated.any():
            break
    assert terminated.any() and obs[terminated, 0].min() == pothole.LENGTH
    obs, reward, terminated, truncated, _ = venv.step(np.zeros(2, dtype=np.int64))
    restarted = ~terminated & (obs[:, 0] == 0.0)
    assert restarted.any() and (reward[restarted] == 0).all()


def test_render_draws_road_potholes_and_car():
    env = gymnasium.make(POT, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    env.step(2)
    second = env.render()
    assert first.shape == (140, 600, 3) and first.dtype == np.uint8
    assert (first == 30).all(axis=-1).any(), "potholes are drawn dark"
    assert not np.array_equal(first, second), "the car moved"


def test_step_hits_on_closed_intervals():
    x = np.array([5.0, 5.0, 8.0, 8.01, 49.0])
    lanes = np.array([0, 1, 0, 0, 1])
    x_next, reward, terminated = pothole_step(x, lanes, np.array([1.0, 1.0, 0.5, 0.5, 1.2]))
    np.testing.assert_allclose(reward, [1 - 0.8, 0.75, 1 - 0.8, 1.0, 0.75])
    np.testing.assert_allclose(x_next, [6.0, 6.0, 8.5, 8.51, 50.0])
    np.testing.assert_array_equal(terminated, [False, False, False, False, True])


@settings(max_examples=30, deadline=None)
@given(st.floats(0.0, 49.9))
def test_hit_probability_matches_stepping_over_a_fine_u_grid(x):
    u = np.linspace(0.5, 1.5, 20001)
    for lane in range(3):
        _, reward, _ = pothole_step(np.full(len(u), x), np.full(len(u), lane), u)
        hits = (reward < pothole.lane_rewards()[lane] - 1e-12).mean()
        assert abs(hits - hit_probability(np.array([x]))[0, lane]) < 1e-3


def test_value_iteration_agrees_with_monte_carlo():
    trees = [oracle_tree(), Leaf(0)]
    exact = expected_returns([tree_policy(t) for t in trees])
    rollouts = rollout_trees(trees, POT, 1000, seed=123)
    se = rollouts.returns.std(axis=1) / np.sqrt(1000)
    assert np.all(np.abs(rollouts.returns.mean(axis=1) - exact) < 4 * se)
    assert abs(exact[0] - RETURN_TOP) < 0.01


def test_best_policy_needs_lane_changes_and_fits_depth_4():
    sol = value_iteration()
    runs = 1 + np.count_nonzero(np.diff(sol.act(sol.x[:, None])))
    assert 8 < runs <= 16, "more runs than a depth-3 tree has leaves, few enough for depth 4"
    tree = oracle_tree(sol)
    assert depth(tree) == 4 and len(set(leaf_actions(tree))) == 3
    assert expected_returns([tree_policy(tree)])[0] > RETURN_TOP - 0.02


def test_lane_0_and_every_depth_1_tree_are_clearly_worse():
    thresholds = np.arange(0.0, 50.0, 0.25)
    trees = [Leaf(a) for a in range(3)] + [
        Split(0, float(t), Leaf(a), Leaf(b))
        for t in thresholds for a in range(3) for b in range(3) if a != b
    ]  # fmt: skip
    table = compile_trees(trees)  # one node table: 1203 policies act quickly
    policies = [lambda obs, k=k: table.act(np.full(len(obs), k), obs) for k in range(len(trees))]
    values = expected_returns(policies, dx=0.05)
    assert values.max() < RETURN_TOP - 5.0
    assert values[0] < RETURN_TOP - 5.0  # always lane 0
    assert values.min() > RETURN_BOTTOM


def test_raising_lam_makes_the_lane_2_detour_not_worth_it():
    low, high = value_iteration(lam=0.25), value_iteration(lam=0.45)
    inside = np.array([[25.0]])  # lane 0 and lane 1 both have a pothole here
    assert low.act(inside)[0] == 2 and high.act(inside)[0] == 0
    assert 2 in low.act(low.x[:, None]) and 2 not in high.act(high.x[:, None])
    assert 1 in high.act(high.x[:, None]), "lane-1 detours still pay"


def test_bounds_bracket_policies_and_q_values_are_consistent():
    sol = value_iteration()
    worst = value_iteration(worst=True)
    assert RETURN_BOTTOM == pytest.approx(worst.start_value) and RETURN_BOTTOM < RETURN_TOP
    np.testing.assert_allclose(sol.v, sol.q.max(axis=1))
    obs = np.array([[0.0], [12.34], [50.0]], dtype=np.float32)
    assert sol.q_at(obs).shape == (3, 3) and sol.act(obs).shape == (3,)
    assert len(POTHOLES[0]) == max(len(lane) for lane in POTHOLES), "lane 0 has the most potholes"


def test_bad_grid_step_raises():
    with pytest.raises(ValueError, match="dx must divide"):
        value_iteration(dx=0.3)


def test_shipped_return_bounds_are_what_value_iteration_computes():
    assert RETURN_TOP == value_iteration().start_value
    assert RETURN_BOTTOM == value_iteration(worst=True).start_value


def test_importing_the_env_runs_no_value_iteration():
    import subprocess
    import sys

    code = (
        "import pastel_lite.pothole_solver as s; calls = []; real = s._backward\n"
        "s._backward = lambda *a, **k: calls.append(1) or real(*a, **k)\n"
        "import importlib, pastel_lite.pothole as p, pastel_lite.features; importlib.reload(p)\n"
        "assert not calls, calls; s.value_iteration(); assert calls"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
