"""Bradley–Terry users: probabilities, simulated answers, noise regimes, bad input."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, strategies as st

from pastel_lite.users import SimulatedUser, noise_beta, prefer_probability, sigmoid


def test_prefer_probability_matches_closed_form():
    v_a, v_b = np.array([1.0, 0.2, -0.3]), np.array([0.2, 1.0, -0.3])
    expected = 1 / (1 + np.exp(-3.0 * (v_a - v_b)))
    np.testing.assert_allclose(prefer_probability(v_a, v_b, beta=3.0), expected, rtol=1e-12)


def test_prefer_probability_broadcasts():
    p = prefer_probability(np.linspace(0, 1, 5)[:, None], np.linspace(0, 1, 3)[None, :], beta=2.0)
    assert p.shape == (5, 3)
    np.testing.assert_allclose(p[0, 0], 0.5)


def test_prefer_probability_is_finite_and_silent_for_huge_gaps():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = prefer_probability([1e6, -1e6, 0.0], 0.0, beta=1.0)
        q = prefer_probability(1.0, 0.0, beta=1e308)
        r = prefer_probability(1e300, -1e300, beta=1e300)  # product overflows to +inf
    np.testing.assert_array_equal(p, [1.0, 0.0, 0.5])
    assert q == 1.0 and r == 1.0


@given(st.floats(-1e6, 1e6), st.floats(0, 1e3))
def test_prefer_probability_is_a_probability_and_antisymmetric(gap, beta):
    p, q = prefer_probability(gap, 0.0, beta), prefer_probability(0.0, gap, beta)
    assert 0.0 <= p <= 1.0
    assert p + q == pytest.approx(1.0, abs=1e-12)


def test_infinite_beta_is_a_step_function():
    p = prefer_probability([0.3, 0.1, 0.2], 0.2, beta=math.inf)
    np.testing.assert_array_equal(p, [1.0, 0.0, 0.5])


def test_zero_beta_is_a_coin():
    np.testing.assert_array_equal(prefer_probability([5.0, -5.0], 0.0, beta=0.0), [0.5, 0.5])


def test_sigmoid_handles_infinities():
    np.testing.assert_array_equal(sigmoid([-np.inf, np.inf]), [0.0, 1.0])


def test_simulated_user_answers_with_the_bradley_terry_frequency():
    user = SimulatedUser([0.5, 0.5, 0.0, 0.0], beta=2.0, rng=np.random.default_rng(0))
    f_a, f_b = np.array([0.8, 0.6, 0.0, 0.0]), np.array([0.2, 0.4, 1.0, 1.0])
    answers = [user.answer(f_a, f_b) for _ in range(4000)]
    p = prefer_probability(0.7, 0.3, beta=2.0)  # utilities of a and b
    assert np.mean(answers) == pytest.approx(p, abs=0.025)
    assert set(answers) == {0, 1}


def test_rational_user_is_deterministic_and_flips_a_fair_coin_at_ties():
    user = SimulatedUser([1.0, 0.0], beta=math.inf, rng=np.random.default_rng(1))
    assert all(user.answer([0.9, 0.0], [0.1, 1.0]) == 1 for _ in range(50))
    assert all(user.answer([0.1, 1.0], [0.9, 0.0]) == 0 for _ in range(50))
    ties = [user.answer([0.5, 0.0], [0.5, 1.0]) for _ in range(2000)]
    assert np.mean(ties) == pytest.approx(0.5, abs=0.04)


def test_same_seed_same_answers():
    def answers(seed):
        user = SimulatedUser([0.25, 0.25, 0.5, 0.0], beta=10.0, rng=np.random.default_rng(seed))
        F = np.random.default_rng(99).random((100, 4))
        return [user.answer(F[i], F[i + 1]) for i in range(99)]

    assert answers(3) == answers(3)
    assert answers(3) != answers(4)


def test_repr_is_readable():
    user = SimulatedUser([0.25, 0.75], beta=10, rng=np.random.default_rng(0))
    assert repr(user) == "SimulatedUser(theta=[0.25, 0.75], beta=10)"


def test_noise_beta_hits_the_requested_error_rate():
    theta = np.array([0.5, 0.25, 0.25, 0.0])
    F = np.random.default_rng(0).random((40, 4))
    beta = noise_beta(theta, F, eps=0.25)
    v = F @ theta
    assert prefer_probability(v.max(), v.min(), beta) == pytest.approx(0.75)
    assert noise_beta(theta, F, eps=0.05) > beta  # an easier regime is a less noisy user


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: prefer_probability(1.0, 0.0, beta=-1.0), "beta must be a number >= 0"),
        (lambda: prefer_probability(1.0, 0.0, beta=math.nan), "beta must be a number >= 0"),
        (lambda: prefer_probability(np.nan, 0.0, beta=1.0), "v_a must be finite"),
        (lambda: prefer_probability(0.0, np.inf, beta=1.0), "v_b must be finite"),
        (lambda: SimulatedUser([[1.0, 0.0]], 1.0, np.random.default_rng(0)), r"theta must have shape \(d,\)"),
        (lambda: SimulatedUser([1.0, np.nan], 1.0, np.random.default_rng(0)), "theta must be finite"),
        (lambda: SimulatedUser([1.0, 0.0], -2.0, np.random.default_rng(0)), "beta must be"),
        (lambda: noise_beta([1.0, 0.0], np.ones((3, 2)), 0.1), "same utility"),
        (lambda: noise_beta([1.0, 0.0], np.ones((3, 3)), 0.1), r"F must have shape \(m, 2\)"),
        (lambda: noise_beta([1.0, 0.0], np.eye(2), 0.5), r"eps must lie in \(0, 0.5\)"),
    ],
)
def test_bad_input_is_explained(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_answer_rejects_features_of_the_wrong_length():
    user = SimulatedUser([0.5, 0.5, 0.0, 0.0], beta=1.0, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="f_a must have 4 features"):
        user.answer([1.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="f_b must be finite"):
        user.answer([1.0, 0.0, 0.0, 0.0], [0.0, np.inf, 0.0, 0.0])


def test_numeric_helpers_are_reexported_from_users():
    import pastel_lite._numeric as numeric
    import pastel_lite.users as users

    assert users.sigmoid is numeric.sigmoid and users.as_finite is numeric.as_finite
    with pytest.raises(ValueError, match="finite"):
        numeric.as_finite([1.0, np.nan], "x", "(n,)")
