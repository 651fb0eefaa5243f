"""Bradley–Terry users: probabilities, simulated answers, noise regimes, bad input."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, strategies as st

from pastel_lite.users import (
    DriftingUser,
    HiddenFeatureUser,
    LapseUser,
    LexicographicUser,
    SimulatedUser,
    SkipUser,
    TieUser,
    noise_beta,
    prefer_probability,
    sigmoid,
)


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


# Users who are not Bradley–Terry.


def _rational(theta=(1.0, 0.0), seed=0):
    return SimulatedUser(np.array(theta), math.inf, np.random.default_rng(seed))


@pytest.mark.parametrize("gap", [1e-3, 10.0])
def test_a_lapse_user_errs_at_its_rate_whatever_the_gap(gap):
    user = LapseUser(_rational(), eps=0.2, rng=np.random.default_rng(1))
    answers = np.array([user.answer([gap, 0.0], [0.0, 0.0]) for _ in range(20_000)])
    wrong = float(np.mean(answers == 0.0))  # the rational base always answers 1
    assert abs(wrong - 0.2) < 4 * math.sqrt(0.2 * 0.8 / 20_000)
    assert set(answers) == {0.0, 1.0}


def test_a_tie_user_says_about_the_same_below_delta_only():
    user = TieUser(_rational((1.0, 1.0)), delta=0.1)
    assert user.answer([0.5, 0.0], [0.0, 0.45]) == 0.5  # gap 0.05
    assert user.answer([0.5, 0.0], [0.0, 0.35]) == 1.0  # gap 0.15: the base decides
    assert user.answer([0.0, 0.3], [0.5, 0.0]) == 0.0


def test_a_skip_user_skips_at_its_rate_and_otherwise_answers_like_its_base():
    base = SimulatedUser(np.array([1.0, 0.0]), 2.0, np.random.default_rng(3))
    twin = SimulatedUser(np.array([1.0, 0.0]), 2.0, np.random.default_rng(3))
    user = SkipUser(base, p_skip=0.3, rng=np.random.default_rng(4))
    answers = [user.answer([0.6, 0.0], [0.2, 0.0]) for _ in range(10_000)]
    skipped = sum(a is None for a in answers)
    assert abs(skipped / 10_000 - 0.3) < 4 * math.sqrt(0.3 * 0.7 / 10_000)
    # the base is asked only when the question is not skipped: same draws as an un-skipped twin
    assert [a for a in answers if a is not None] == [
        float(twin.answer([0.6, 0.0], [0.2, 0.0])) for _ in range(10_000 - skipped)
    ]


def test_a_lexicographic_user_follows_its_rules_in_order():
    # "return (feature 0) must reach 0.9; then fewer leaves (feature 1 is simplicity) >= 0.5; then simplest"
    user = LexicographicUser([(0, 0.9), (1, 0.5)], last=1)
    assert user.answer([0.95, 0.1], [0.85, 0.9]) == 1.0  # only a reaches the return threshold
    assert user.answer([0.95, 0.1], [0.92, 0.6]) == 0.0  # both do; only b is simple enough
    assert user.answer([0.95, 0.7], [0.92, 0.6]) == 1.0  # both pass both: the simpler wins
    assert user.answer([0.5, 0.6], [0.4, 0.6]) == 0.5  # neither reaches 0.9, both simple, equal
    with pytest.raises(ValueError, match="same length > 1"):
        user.answer([0.5], [0.4])


def test_a_drifting_user_answers_with_weights_that_move_to_the_end():
    user = DriftingUser([1.0, 0.0], [0.0, 1.0], n=5, beta=math.inf, rng=np.random.default_rng(0))
    a, b = [1.0, 0.0], [0.0, 1.0]  # the start prefers a, the end prefers b
    answers = [user.answer(a, b) for _ in range(7)]
    assert answers[:2] == [1.0, 1.0] and answers[3:] == [0.0] * 4
    assert answers[2] in (0.0, 1.0)  # halfway (k = 2) a and b tie: a rational user flips a coin
    assert user.theta.tolist() == [0.0, 1.0]


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: LapseUser(_rational(), eps=1.5, rng=np.random.default_rng(0)), "mistake rate"),
        (lambda: TieUser(_rational(), delta=-1.0), "smallest gap"),
        (lambda: TieUser(_rational(), delta=float("nan")), "smallest gap"),
        (lambda: SkipUser(_rational(), p_skip=1.0, rng=np.random.default_rng(0)), "never answer"),
        (lambda: LexicographicUser([], last=0), "at least one"),
        (lambda: LexicographicUser([(0, float("nan"))], last=0), "finite threshold"),
        (lambda: DriftingUser([1.0, 0.0], [1.0], n=5, beta=1.0, rng=np.random.default_rng(0)), "theta_end"),
        (lambda: DriftingUser([1.0, 0.0], [0.0, 1.0], n=1, beta=1.0, rng=np.random.default_rng(0)), "n "),
    ],
)
def test_bad_user_settings_are_refused_with_what_to_change(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_a_hidden_feature_user_prefers_by_what_the_features_do_not_show():
    from pastel_lite.pastel import ask
    from pastel_lite.trees import Leaf

    base = SimulatedUser(np.array([1.0, 0.0]), math.inf, np.random.default_rng(0))
    user = HiddenFeatureUser(base, hidden=lambda tree: float(tree == Leaf(1)), weight=2.0)
    F, trees = np.array([[0.9, 0.0], [0.1, 0.0]]), [Leaf(0), Leaf(1)]
    assert ask(user, F, trees, 0, 1) == 0.0  # 0.9 < 0.1 + 2: the hidden feature wins
    assert ask(user, F, trees, 1, 0) == 1.0
    assert user.utility(F[1], trees[1]) == pytest.approx(2.1)
    with pytest.raises(ValueError, match="needs the two trees"):
        user.answer(F[0], F[1])
    with pytest.raises(ValueError, match="must be finite"):
        HiddenFeatureUser(base, hidden=lambda tree: 0.0, weight=float("nan"))
