"""Rebuilding toward an estimate's lanes: `pothole_solver.preferred_lanes`, `oracles.preferred_actions`
and `EvolveConfig.theta_labels` in the EA."""

import numpy as np
import pytest

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.evolve import EvolveConfig, generation, init_populations
from pastel_lite.metric import score_features
from pastel_lite.oracles import preferred_actions
from pastel_lite.pastel_config import PastelConfig
from pastel_lite.population import load_population
from pastel_lite.pothole_road import LENGTH
from pastel_lite.pothole_solver import (
    PREFERENCE_DX,
    PREFERENCE_RATIOS,
    RETURN_BOTTOM,
    RETURN_TOP,
    lanes_tree,
    oracle_tree,
    preferred_lanes,
    value_iteration,
)
from pastel_lite.trees import Leaf

GRID = np.linspace(0.0, LENGTH, round(LENGTH / PREFERENCE_DX) + 1)[:-1, None]  # the road, not its end


def test_return_alone_gives_the_return_optimum_lanes():
    optimum = value_iteration(dx=PREFERENCE_DX)
    q = optimum.q_at(GRID)
    lanes, gaps = preferred_lanes(np.array([[1.0, 0.3, 0.2, 0.0]]), GRID)
    clear = np.sort(q, axis=1)[:, -1] - np.sort(q, axis=1)[:, -2] > 1e-9  # no tie between the two best
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(lanes[0][clear], q.argmax(axis=1)[clear])
    np.testing.assert_allclose(gaps[0], (q.max(axis=1) - q.min(axis=1)) / (RETURN_TOP - RETURN_BOTTOM))


def test_slow_lane_alone_never_drives_in_the_fast_lane():
    lanes, gaps = preferred_lanes(np.array([[0.0, 0.5, 0.0, 0.5]]), GRID)
    assert (lanes[0] > 0).all()
    assert (gaps > 0).all()


def test_the_shared_table_gives_the_exact_solve_on_its_ratios_and_scales_the_gaps():
    r = np.arange(PREFERENCE_RATIOS + 1)[::20] / PREFERENCE_RATIOS
    thetas = np.stack([1 - r, 0.1 + 0 * r, 0.2 + 0 * r, r], axis=1) * 0.7
    fast, fast_gaps = preferred_lanes(thetas, GRID)
    exact, exact_gaps = preferred_lanes(thetas, GRID, ratios=None)
    np.testing.assert_array_equal(fast, exact)
    np.testing.assert_allclose(fast_gaps, exact_gaps, rtol=1e-9, atol=1e-15)


def test_a_negative_weight_is_solved_directly_and_is_the_worst_lanes():
    lanes, _ = preferred_lanes(np.array([[-1.0, 0.0, 0.0, 0.0]]), GRID)
    worst = value_iteration(dx=PREFERENCE_DX, worst=True).q_at(GRID)
    clear = np.ptp(worst, axis=1) > 1e-9
    np.testing.assert_array_equal(lanes[0][clear], worst.argmin(axis=1)[clear])


def test_bad_thetas_are_refused_with_the_shape_expected():
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        preferred_lanes(np.ones((2, 3)), GRID)


@pytest.mark.parametrize("theta", [(0.5, 0.0, 0.0, 0.5), (0.25, 0.0, 0.0, 0.75), (0.75, 0.0, 0.0, 0.25)])
def test_the_preferred_lanes_beat_every_lane_and_the_return_optimum_under_the_real_features(theta):
    """The step reward's scaling of return against slow-lane share is the feature map's: measured by
    rollouts, the tree of the preferred lanes has the highest utility of these trees."""
    theta = np.array(theta)
    lanes, _ = preferred_lanes(theta[None], GRID)
    mine = lanes_tree(GRID[:, 0], lanes[0])
    others = [Leaf(0), Leaf(1), Leaf(2), oracle_tree()]
    utility = score_features(POTHOLE, [mine, *others], 100) @ theta
    assert utility[0] > utility[1:].max() + 0.005


def test_preferred_actions_is_pothole_worlds_and_refuses_cartpole():
    obs = GRID[::50]
    lanes, gaps = preferred_actions(POTHOLE, np.array([[0.5, 0, 0, 0.5]]), obs)
    expected = preferred_lanes(np.array([[0.5, 0, 0, 0.5]]), obs)
    np.testing.assert_array_equal(lanes, expected[0])
    np.testing.assert_array_equal(gaps, expected[1])
    with pytest.raises(ValueError, match="no solver for a preference"):
        preferred_actions(CARTPOLE, np.ones((1, 4)), np.zeros((3, 4)))


def test_settings_leave_theta_labels_out_while_off():
    assert "theta_labels" not in EvolveConfig().settings()
    assert EvolveConfig(theta_labels=0.5).settings()["theta_labels"] == 0.5
    assert PastelConfig().ea(POTHOLE).theta_labels == 0.5
    assert PastelConfig().ea(CARTPOLE).theta_labels == 0.0
    with pytest.raises(ValueError, match=r"share in \[0, 1\]"):
        EvolveConfig(theta_labels=1.5)


def _generations(config: EvolveConfig, thetas: np.ndarray, n: int) -> list:
    from pastel_lite.evaluate import Evaluator

    population = load_population(POTHOLE)
    evaluator = Evaluator(POTHOLE)
    pops = init_populations(thetas, population.trees, evaluator.features(population.trees), config.population)
    rng = np.random.default_rng(3)
    for _ in range(n):
        pops, best = generation(thetas, pops, evaluator, population.dataset, rng, config)
    return best


def test_an_ea_with_theta_labels_finds_the_slow_lane_detours_the_return_oracle_does_not():
    """theta (0.5, 0, 0, 0.5) wants the slow lanes with detours around their potholes; rebuilt toward
    the return oracle's lanes (fast, with its own detours) the EA keeps a single slow-lane leaf."""
    theta = np.array([[0.5, 0.0, 0.0, 0.5]])
    on = _generations(EvolveConfig(theta_labels=1.0, generations=1), theta, 12)[0]
    off = _generations(EvolveConfig(generations=1), theta, 12)[0]
    utility = score_features(POTHOLE, [on, off], 100) @ theta[0]
    assert utility[0] > utility[1] + 0.03


def test_theta_labels_are_deterministic():
    thetas = np.array([[0.5, 0.0, 0.0, 0.5], [0.2, 0.3, 0.1, 0.4]])
    config = EvolveConfig(theta_labels=0.5, population=8, elitism=2)
    assert _generations(config, thetas, 3) == _generations(config, thetas, 3)
