"""Estimate ensemble: Xavier init, Eq. 8 update, anchored refit, Eq. 7 query selection, vote, diagnostics."""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp
from sklearn.linear_model import LogisticRegression

from pastel_lite.estimates import (
    cosine_to,
    diff_scores,
    estimate_spread,
    fit_estimates,
    init_estimates,
    mean_estimate,
    pair_scores,
    recommend,
    select_pair,
    update,
)
from pastel_lite.users import SimulatedUser, sigmoid


def log_likelihood(theta, diff, o):
    """Bradley–Terry log-likelihood of answer `o` (with o = 0.5 the half-half mixture)."""
    z = theta @ diff
    return o * -np.logaddexp(0, -z) + (1 - o) * -np.logaddexp(0, z)


def test_init_is_xavier_uniform_and_seeded():
    E = init_estimates(4000, 6, np.random.default_rng(0))
    r = math.sqrt(6 / 6)
    assert E.shape == (4000, 6)
    assert E.min() >= -r and E.max() <= r
    assert E.std() == pytest.approx(r / math.sqrt(3), rel=0.02)  # std of U(-r, r)
    np.testing.assert_array_equal(
        init_estimates(3, 4, np.random.default_rng(5)), init_estimates(3, 4, np.random.default_rng(5))
    )


@pytest.mark.parametrize("o", [0.0, 0.5, 1.0])
def test_update_is_one_gradient_ascent_step_on_the_log_likelihood(o):
    rng = np.random.default_rng(1)
    E = init_estimates(3, 4, rng)
    f_a, f_b = rng.random(4), rng.random(4)
    alpha, h = 0.3, 1e-6
    for theta, new in zip(E, update(E, f_a, f_b, o, alpha)):
        grad = np.array(
            [
                (log_likelihood(theta + h * e, f_a - f_b, o) - log_likelihood(theta - h * e, f_a - f_b, o))
                / (2 * h)
                for e in np.eye(4)
            ]
        )
        np.testing.assert_allclose(new, theta + alpha * grad, atol=1e-8)


def test_update_returns_a_new_array_and_moves_towards_the_winner():
    E = np.zeros((2, 2))
    new = update(E, [1.0, 0.0], [0.0, 1.0], 1, alpha=1.0)
    assert np.all(E == 0)
    np.testing.assert_allclose(new, [[0.5, -0.5], [0.5, -0.5]])
    np.testing.assert_allclose(update(new, [1.0, 0.0], [0.0, 1.0], 0.5, 1.0)[0, 0] < 0.5, True)


def test_many_answers_agree_with_sklearn_logistic_regression():
    rng = np.random.default_rng(0)
    user = SimulatedUser(rng.dirichlet(np.ones(4)), beta=10.0, rng=rng)
    A, B = rng.random((1000, 4)), rng.random((1000, 4))
    o = np.array([user.answer(a, b) for a, b in zip(A, B)])
    w = LogisticRegression(fit_intercept=False, C=1e6).fit(A - B, o).coef_[0]
    E = init_estimates(4, 4, rng)
    for _ in range(2):
        for a, b, y in zip(A, B, o):
            E = update(E, a, b, y, alpha=0.1)
    assert np.all(cosine_to(E, w) >= 0.99)
    assert cosine_to(mean_estimate(E), w) >= 0.99


def brute_force_scores(E, F, eta):
    """Eq. 7 by a double loop: the mean cosine of the two hypothetical updates, per pair."""
    scores = {}
    for i in range(len(F)):
        for k in range(i + 1, len(F)):
            cosines = []
            for theta in E:
                a = update(theta[None], F[i], F[k], 1, eta)[0]
                b = update(theta[None], F[i], F[k], 0, eta)[0]
                na, nb = np.linalg.norm(a), np.linalg.norm(b)
                cosines.append(a @ b / (na * nb) if na * nb > 0 else 0.0)
            scores[i, k] = np.mean(cosines)
    return scores


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 7).flatmap(lambda m: hnp.arrays(float, (m, 3), elements=st.floats(0, 1))),
    hnp.arrays(float, (3, 3), elements=st.floats(-2, 2)),
    st.sampled_from([0.1, 1.0, 10.0]),
    st.data(),
)
def test_select_pair_matches_a_brute_force_double_loop(F, E, eta, data):
    m = len(F)
    all_pairs = [(i, k) for i in range(m) for k in range(i + 1, m)]
    asked = data.draw(st.lists(st.sampled_from(all_pairs), max_size=len(all_pairs)))
    scores = brute_force_scores(E, F, eta)
    pairs, fast = pair_scores(E, F, eta)
    np.testing.assert_allclose(fast, [scores[tuple(p)] for p in pairs], atol=1e-9)

    def rank(p):  # fresh before asked before identical rows, then lower score
        identical = bool(np.all(F[p[0]] == F[p[1]]))
        return (2 if identical else int(p in asked or p[::-1] in asked), scores[p])

    chosen = select_pair(E, F, eta, asked=[p[::-1] for p in asked])  # order within a pair is free
    best = min(all_pairs, key=rank)
    assert rank(chosen)[0] == rank(best)[0]
    assert rank(chosen)[1] <= rank(best)[1] + 1e-9


def test_diff_scores_of_chosen_pairs_equal_the_brute_force_scores():
    rng = np.random.default_rng(4)
    E, F = rng.uniform(-2, 2, size=(3, 4)), rng.random((6, 4))
    pairs = np.array([[4, 1], [0, 5], [2, 3]])  # any order, either way round
    scores = brute_force_scores(E, F, 0.5)
    expected = [scores[(i, k)] if i < k else brute_force_scores(E, F[[i, k]], 0.5)[(0, 1)] for i, k in pairs]
    np.testing.assert_allclose(diff_scores(E, F, pairs, 0.5), expected, atol=1e-12)
    all_pairs, all_scores = pair_scores(E, F, 0.5)
    np.testing.assert_array_equal(diff_scores(E, F, all_pairs, 0.5), all_scores)
    assert diff_scores(E, F, np.zeros((0, 2), dtype=int), 0.5).shape == (0,)
    with pytest.raises(ValueError, match=r"pairs must hold row indices of F in 0..5"):
        diff_scores(E, F, [[0, 6]], 0.5)


def test_select_pair_prefers_pairs_that_turn_the_estimate_and_breaks_ties_by_index():
    E = np.array([[1.0, 0.0]])
    F = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    pairs, scores = pair_scores(E, F, eta=1.0)
    score = dict(zip(map(tuple, pairs.tolist()), scores))
    # (0, 1) differs only along theta: either answer only rescales it, cosine 1.
    assert score[0, 1] == pytest.approx(1.0)
    assert score[1, 2] == score[1, 3] < score[0, 2] < 1.0
    assert select_pair(E, F, eta=1.0) == (1, 2)  # (1, 3) scores the same: lowest index wins
    assert select_pair(E, F, eta=1.0, asked=[(2, 1)]) == (1, 3)


def test_select_pair_falls_back_to_asked_then_identical_pairs():
    E = np.array([[1.0, 0.0]])
    F = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    assert select_pair(E, F, 1.0, asked=[(0, 1), (0, 2)]) == (0, 1)
    assert select_pair(E, [[0.5, 0.5], [0.5, 0.5]], 1.0) == (0, 1)


def test_select_pair_with_zero_estimates_has_no_nan():
    F = np.random.default_rng(0).random((6, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, scores = pair_scores(np.zeros((3, 4)), F, eta=1.0)
        i, k = select_pair(np.zeros((3, 4)), F, eta=1.0)
    # From theta = 0 the two updates point in opposite directions: cosine exactly -1.
    np.testing.assert_allclose(scores, -1.0)
    assert (i, k) == (0, 1)
    # theta = (40, 0), diff = (40, 0): sigmoid(1600) == 1.0, so theta^(b) = theta - diff = 0;
    # a zero vector has cosine 0 by convention.
    _, one = pair_scores(np.array([[40.0, 0.0]]), [[40.0, 0.0], [0.0, 0.0]], eta=1.0)
    np.testing.assert_array_equal(one, [0.0])


def test_select_pair_is_deterministic():
    rng = np.random.default_rng(2)
    E, F = init_estimates(8, 4, rng), rng.random((200, 4))
    assert select_pair(E, F, 1.0) == select_pair(E.copy(), F.copy(), 1.0)


def test_recommend_counts_votes_and_breaks_ties_at_random():
    F = np.array([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]])
    E = np.array([[1.0, 0.0], [1.0, 0.1], [0.0, 1.0]])
    assert recommend(E, F, np.random.default_rng(0)) == 0
    tied = np.array([[1.0, 0.0], [0.0, 1.0]])
    picks = {recommend(tied, F, np.random.default_rng(s)) for s in range(40)}
    assert picks == {0, 1}
    assert recommend(tied, F, np.random.default_rng(7)) == recommend(tied, F, np.random.default_rng(7))


def test_diagnostics():
    E = np.array([[1.0, 0.0], [3.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(mean_estimate(E), [4 / 3, 0.0])
    np.testing.assert_allclose(estimate_spread(E), [np.std([1.0, 3.0, 0.0]), 0.0])
    np.testing.assert_allclose(cosine_to(E, [1.0, 1.0]), [1 / math.sqrt(2)] * 2 + [0.0])
    assert cosine_to([2.0, 0.0], [-1.0, 0.0]) == pytest.approx(-1.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: update(np.zeros((2, 4)), np.ones(3), np.zeros(3), 1, 0.1), r"f_a must have shape \(4,\)"),
        (
            lambda: update(np.zeros((2, 4)), np.ones(4), np.zeros(4), 1, 0.0),
            "alpha must be a finite number > 0",
        ),
        (lambda: update(np.zeros((2, 4)), np.ones(4), np.zeros(4), 2, 0.1), "o must be 1"),
        (lambda: update(np.zeros(4), np.ones(4), np.zeros(4), 1, 0.1), r"estimates must have shape \(n, d\)"),
        (lambda: update(np.zeros((2, 4)), np.ones(4), [0, np.nan, 0, 0], 1, 0.1), "f_b must be finite"),
        (lambda: select_pair(np.zeros((2, 4)), np.ones((1, 4)), 1.0), "m >= 2 rows"),
        (lambda: select_pair(np.zeros((2, 4)), np.ones((5, 3)), 1.0), r"F must have shape \(m, 4\)"),
        (lambda: select_pair(np.zeros((2, 4)), np.full((3, 4), np.inf), 1.0), "F must be finite"),
        (lambda: select_pair(np.zeros((2, 4)), np.eye(4), -1.0), "eta must be"),
        (lambda: select_pair(np.zeros((2, 4)), np.eye(4), 1.0, asked=[(1, 4)]), "two different row indices"),
        (lambda: recommend(np.zeros((2, 4)), np.ones((3, 2)), np.random.default_rng(0)), r"shape \(m, 4\)"),
        (lambda: init_estimates(0, 4, np.random.default_rng(0)), "n >= 1"),
        (lambda: cosine_to(np.zeros((2, 3)), np.ones(4)), r"shape \(n, 4\)"),
    ],
)
def test_bad_input_is_explained(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_fit_estimates_without_answers_returns_the_anchors():
    anchors = np.array([[0.5, -1.0, 0.2], [-0.3, 0.4, 1.0]])
    empty = np.zeros((0, 3))
    assert np.array_equal(fit_estimates(anchors, empty, np.zeros(0), 3.0, False), anchors)
    assert np.array_equal(fit_estimates(anchors, empty, np.zeros(0), 3.0, True), np.maximum(anchors, 0))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.booleans())
def test_fit_estimates_satisfies_the_optimality_conditions(seed, nonnegative):
    """Gradient ~0 on free coordinates; at a bound theta_i = 0 the gradient points outwards (KKT)."""
    rng = np.random.default_rng(seed)
    anchors, D = rng.normal(size=(3, 4)), rng.normal(size=(12, 4))
    O = rng.choice([0.0, 0.5, 1.0], size=12)
    E = fit_estimates(anchors, D, O, 2.0, nonnegative)
    for theta, anchor in zip(E, anchors):
        grad = D.T @ (sigmoid(D @ theta) - O) + (theta - anchor) / 4.0
        free = theta > 1e-9 if nonnegative else np.ones(4, dtype=bool)
        assert np.allclose(grad[free], 0, atol=1e-5)
        if nonnegative:
            assert (theta >= 0).all() and (grad[~free] >= -1e-5).all()


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.booleans())
def test_counted_answers_fit_as_repeated_answers(seed, nonnegative):
    """An answer counted 2 (or 3) fits as that answer given twice (or three times); counts of 1 change
    nothing."""
    rng = np.random.default_rng(seed)
    anchors, D = rng.normal(size=(3, 4)), rng.normal(size=(6, 4))
    O = rng.choice([0.0, 0.5, 1.0], size=6)
    counts = rng.integers(1, 4, size=6)
    repeated = np.repeat(np.arange(6), counts)
    counted = fit_estimates(anchors, D, O, 2.0, nonnegative, counts.astype(float))
    assert np.allclose(counted, fit_estimates(anchors, D[repeated], O[repeated], 2.0, nonnegative), atol=1e-7)
    ones = fit_estimates(anchors, D, O, 2.0, nonnegative, np.ones(6))
    assert np.array_equal(ones, fit_estimates(anchors, D, O, 2.0, nonnegative))
    with pytest.raises(ValueError, match="one positive count per row"):
        fit_estimates(anchors, D, O, 2.0, nonnegative, np.ones(5))


def _map_fit_all_iterations(theta, anchor, D, O, lam):
    """The nonnegative anchored fit as it ran before it stopped on a repeated state: `(theta,
    iterations)`, every one of its 100 iterations run unless the gradient or the line search ends it."""

    def objective(th):
        z = D @ th
        return float(np.sum(np.logaddexp(0.0, z) - O * z) + 0.5 * lam * np.sum((th - anchor) ** 2))

    value = objective(theta)
    for iterations in range(1, 101):  # noqa: B007 (the count is returned)
        p = sigmoid(D @ theta)
        grad = D.T @ (p - O) + lam * (theta - anchor)
        free = ~((theta <= 0.0) & (grad > 0.0))
        if not free.any() or np.max(np.abs(grad[free])) < 1e-10:
            break
        hess = (D[:, free] * (p * (1.0 - p))[:, None]).T @ D[:, free] + lam * np.eye(int(free.sum()))
        direction = np.zeros_like(theta)
        direction[free] = np.linalg.solve(hess, grad[free])
        step = 1.0
        while True:
            candidate = np.maximum(theta - step * direction, 0.0)
            new_value = objective(candidate)
            if new_value <= value - 1e-4 * grad @ (theta - candidate) or step < 1e-12:
                break
            step *= 0.5
        if new_value >= value and step < 1e-12:
            break
        theta, value = candidate, new_value
    return theta, iterations


def test_fit_stops_on_a_repeated_state_with_the_same_bits():
    """A fit whose Newton step leaves theta where it was stops at once; it returns the bits the full
    100 iterations gave (some of these problems stall so, as PotholeWorld fits did)."""
    stalled = 0
    for seed in range(150):
        rng = np.random.default_rng(seed)
        T = int(rng.integers(5, 41))
        F = rng.random((2 * T, 4))
        D, theta = F[:T] - F[T:], 10 * rng.dirichlet(np.ones(4))
        O = (rng.random(T) < sigmoid(D @ theta)).astype(float)
        anchor = rng.random(4)
        reference, iterations = _map_fit_all_iterations(anchor.copy(), anchor, D, O, 1 / 9)
        fitted = fit_estimates(anchor[None], D, O, 3.0, True)[0]
        assert fitted.tobytes() == reference.tobytes(), seed
        stalled += iterations == 100
    assert stalled >= 1  # the stop was taken, not only the gradient test


def test_fit_estimates_with_a_weak_prior_finds_the_users_direction():
    rng = np.random.default_rng(0)
    theta = np.array([0.6, 0.2, 0.2, 0.0])
    D = rng.uniform(-1, 1, size=(2000, 4))
    O = (rng.random(2000) < sigmoid(10 * D @ theta)).astype(float)
    E = fit_estimates(rng.uniform(0, 1.2, size=(4, 4)), D, O, 100.0, True)
    assert (cosine_to(E, theta) > 0.99).all()


def test_fit_estimates_explains_bad_answers():
    with pytest.raises(ValueError, match="one answer in"):
        fit_estimates(np.zeros((2, 3)), np.ones((2, 3)), np.array([1.0, 0.3]), 1.0, False)
    with pytest.raises(ValueError, match="prior_scale"):
        fit_estimates(np.zeros((2, 3)), np.ones((2, 3)), np.array([1.0, 0.0]), 0.0, False)
    with pytest.raises(ValueError, match=r"diffs must have shape \(m, 3\)"):
        fit_estimates(np.zeros((2, 3)), np.ones((3, 2)), np.array([1.0, 0.0, 1.0]), 1.0, False)
