"""The particle posterior: prior draws, Bradley–Terry weights, answer information, expected scores."""

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from pastel_lite.posterior import (
    Particles,
    _heaviest,
    answer_information,
    answer_probability,
    direction_information,
    draw_particles,
    expected_scores,
    log_likelihood,
    normalise,
    normalised_utilities,
    posterior_weights,
    recommend_expected,
    recommendation_confidence,
    share_quantiles,
    weighted_quantiles,
)
from pastel_lite.selection import select_pair_information
from pastel_lite.users import SimulatedUser


def particles(n=2000, d=4, seed=0):
    return draw_particles(n, d, np.random.default_rng(seed))


def test_draws_are_simplex_directions_with_log_uniform_scales_and_seeded():
    p = particles(5000)
    assert p.directions.shape == (5000, 4) and (p.directions >= 0).all()
    assert np.allclose(p.directions.sum(axis=1), 1.0)
    assert p.scales.min() >= 1.0 and p.scales.max() <= 100.0
    # log-uniform: about half the scales below the geometric middle, 10
    assert abs(np.mean(p.scales < 10.0) - 0.5) < 0.03
    assert np.array_equal(p.thetas, p.directions * p.scales[:, None])
    assert np.array_equal(particles(50).thetas, particles(50).thetas)
    assert not np.array_equal(particles(50).thetas, particles(50, seed=1).thetas)


def test_weights_are_the_normalised_bradley_terry_likelihood():
    p = particles(300)
    rng = np.random.default_rng(1)
    diffs, answers = rng.uniform(-1, 1, size=(5, 4)), np.array([1.0, 0.0, 0.5, 1.0, 0.0])
    w = posterior_weights(p, diffs, answers)
    prob = 1 / (1 + np.exp(-(p.thetas @ diffs.T)))  # (P, T)
    brute = np.prod(prob**answers * (1 - prob) ** (1 - answers), axis=1)
    assert np.allclose(w, brute / brute.sum()) and np.isclose(w.sum(), 1.0)
    assert np.allclose(posterior_weights(p, np.zeros((0, 4)), []), 1 / 300)  # no answer: the prior
    assert np.allclose(normalise(log_likelihood(p, diffs, answers)), w)


def test_weights_concentrate_on_the_users_direction():
    p = particles(20000)
    theta = np.array([0.25, 0.25, 0.5, 0.0])
    user = SimulatedUser(theta, 10.0, np.random.default_rng(3))
    F = np.random.default_rng(4).uniform(size=(60, 4))
    pairs = np.random.default_rng(5).integers(60, size=(80, 2))
    answers = [user.answer(F[a], F[b]) for a, b in pairs]
    w = posterior_weights(p, F[pairs[:, 0]] - F[pairs[:, 1]], answers)
    mean = w @ p.directions
    assert mean @ theta / np.linalg.norm(mean) / np.linalg.norm(theta) > 0.95
    prior_mean = p.directions.mean(axis=0)
    assert prior_mean @ theta / np.linalg.norm(prior_mean) / np.linalg.norm(theta) < 0.85


def test_counted_answers_weigh_their_log_likelihood_terms():
    rng = np.random.default_rng(5)
    p, diffs, answers = particles(50), rng.normal(size=(3, 4)), [1.0, 0.0, 0.5]
    each = [log_likelihood(p, diffs[t : t + 1], [answers[t]]) for t in range(3)]
    counted = log_likelihood(p, diffs, answers, [0.25, 0.5, 1.0])
    np.testing.assert_allclose(counted, 0.25 * each[0] + 0.5 * each[1] + each[2])
    np.testing.assert_array_equal(log_likelihood(p, diffs, answers), log_likelihood(p, diffs, answers, None))
    with pytest.raises(ValueError, match="one count per answer"):
        log_likelihood(p, diffs, answers, [1.0, 1.0])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000))
def test_answer_information_matches_its_definition(seed):
    rng = np.random.default_rng(seed)
    p = Particles(rng.dirichlet(np.ones(3), size=40), rng.uniform(1, 30, size=40))
    w = rng.dirichlet(np.ones(40))
    diffs = rng.uniform(-1, 1, size=(7, 3))
    info = answer_information(p, w, diffs, top=40)

    def H(q):
        return -(q * np.log(q) + (1 - q) * np.log(1 - q))

    for row, value in zip(diffs, info):
        q = 1 / (1 + np.exp(-(p.thetas @ row)))
        q = np.clip(q, 1e-12, 1 - 1e-12)
        assert np.isclose(value, H(w @ q) - w @ H(q), atol=1e-9)
    assert (info >= -1e-12).all()
    assert np.allclose(answer_information(p, w, np.zeros((2, 3)), top=40), 0.0)  # a tie tells nothing


ATOL_NEAR_CERTAIN = 5e-14
"""Nats. Where the answer is nearly certain, `H(E[p])` is the entropy of a mean within 1e-10 of 0 or 1,
so its rounding is about `|log(1 - p)|` ulps of 1 and no longer relative to the tiny information:
seed 3503's pair with information 2.4295e-10 (a long-double sum gives 2.42946e-10) is off by
9.6e-15 in `answer_information` and 8.7e-16 in the formula here (the bound was 1e-14 before)."""


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(1, 300),
    st.integers(1, 90),
    st.sampled_from([1, 7, 64, 1 << 22]),
    st.sampled_from([1, 5, 256, 1 << 14]),
)
@example(3503, 134, 44, 1, 1)  # a nearly certain answer: see ATOL_NEAR_CERTAIN
def test_answer_information_matches_the_plain_formula_whatever_the_blocks(seed, n_pairs, top, chunk, block):
    """The two-transcendental, in-place computation gives every pair the plain formula's value
    (`sigmoid`, then the entropy of the unclipped probabilities) to rounding, and the same bits
    whatever the block boundaries (its ufuncs work entry by entry)."""
    import pastel_lite.posterior as posterior
    from pastel_lite._numeric import sigmoid

    rng = np.random.default_rng(seed)
    p = Particles(rng.dirichlet(np.ones(4), size=100), rng.uniform(0.1, 300, size=100))
    w = rng.dirichlet(np.ones(100))
    diffs = rng.uniform(-1, 1, size=(n_pairs, 4)) * rng.choice([1e-3, 1.0, 30.0], size=(n_pairs, 1))
    thetas, wt = posterior._top(p, w, top)
    z = diffs @ thetas.T
    q = sigmoid(z)
    entropy = np.logaddexp(0.0, -np.abs(z)) + np.abs(z) * sigmoid(-np.abs(z))  # of sigmoid(z), exact
    expected = posterior.answer_entropy(q @ wt) - entropy @ wt
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(posterior, "_CHUNK", chunk)
        got = {}
        for size in (block, 1 << 14):
            patch.setattr(posterior, "_BLOCK", size)
            got[size] = answer_information(p, w, diffs, top=top)
    assert got[block].tobytes() == got[1 << 14].tobytes()
    assert np.allclose(got[block], expected, rtol=1e-12, atol=ATOL_NEAR_CERTAIN)
    h = np.empty(z.size)
    s = z.copy().reshape(-1)
    posterior._sigmoid_and_entropy(s, h)
    assert np.allclose(s, q.reshape(-1), rtol=1e-13, atol=0.0)
    clipped = posterior.answer_entropy(q).reshape(-1)  # the clipped entropy differs only where p < 1e-12
    assert np.allclose(h, clipped, rtol=1e-12, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 10_000),
    st.integers(1, 120),
    st.integers(1, 90),
    st.sampled_from([1, 3, 8]),
    st.sampled_from([1e-3, 1.0, 30.0]),
)
def test_direction_information_is_its_exact_sum_over_scales(seed, n_pairs, top, scales, size):
    """The table's interpolation gives every pair the exact definition's value within 1e-7 nats:
    each direction's chance the mean of `sigmoid(a_k z)` over the weighted scale quantiles."""
    import pastel_lite.posterior as posterior
    from pastel_lite._numeric import sigmoid

    rng = np.random.default_rng(seed)
    p = Particles(rng.dirichlet(np.ones(4), size=100), rng.uniform(0.5, 100, size=100))
    w = rng.dirichlet(np.ones(100))
    diffs = rng.uniform(-1, 1, size=(n_pairs, 4)) * size
    thetas, wt = posterior._top(p, w, top)
    atoms = weighted_quantiles(thetas.sum(axis=1)[:, None], wt, (np.arange(scales) + 0.5) / scales)[:, 0]
    z = diffs @ (thetas / thetas.sum(axis=1)[:, None]).T
    q = np.mean([sigmoid(a * z) for a in atoms], axis=0)
    exact = posterior.answer_entropy(q @ wt) - posterior.answer_entropy(q) @ wt
    got = direction_information(p, w, diffs, top=top, scales=scales)
    assert np.allclose(got, exact, rtol=0.0, atol=1e-7)
    with pytest.MonkeyPatch.context() as patch:  # blocks of one pair: the same to rounding
        patch.setattr(posterior, "_BLOCK", 1)
        one = direction_information(p, w, diffs, top=top, scales=scales)
    assert np.allclose(one, got, rtol=1e-12, atol=1e-12)


def test_direction_information_is_the_answer_information_when_every_scale_is_one():
    """With one scale for every particle there is nothing to average over: the answer's chance is
    each particle's own, so the information about the direction is the information about theta."""
    rng = np.random.default_rng(3)
    p = Particles(rng.dirichlet(np.ones(4), size=300), np.full(300, 7.0))
    w = rng.dirichlet(np.ones(300))
    diffs = rng.uniform(-1, 1, size=(50, 4))
    for scales in (1, 8):
        got = direction_information(p, w, diffs, top=300, scales=scales)
        np.testing.assert_allclose(got, answer_information(p, w, diffs, top=300), rtol=0.0, atol=1e-7)
    assert np.allclose(direction_information(p, w, np.zeros((2, 4)), top=300), 0.0)  # a tie tells nothing
    with pytest.raises(ValueError, match="scales must be at least 1"):
        direction_information(p, w, diffs, scales=0)
    with pytest.raises(ValueError, match="positive scale"):
        direction_information(Particles(p.directions, np.zeros(300)), w, diffs, top=300)


def test_answer_information_uses_the_heaviest_particles():
    p = particles(100)
    w = np.zeros(100)
    w[[3, 7]] = 0.5
    diffs = np.random.default_rng(0).uniform(-1, 1, size=(4, 4))
    two = Particles(p.directions[[3, 7]], p.scales[[3, 7]])
    assert np.allclose(
        answer_information(p, w, diffs, top=2), answer_information(two, [0.5, 0.5], diffs, top=2)
    )


def test_answer_probability_is_the_heaviest_particles_mean_chance():
    p = particles(100)
    w = np.zeros(100)
    w[[3, 7]] = [0.25, 0.75]
    diff = np.array([0.5, -0.2, 0.1, 0.0])
    chance = 1.0 / (1.0 + np.exp(-(p.thetas[[3, 7]] @ diff)))
    assert np.isclose(answer_probability(p, w, diff, top=2), 0.25 * chance[0] + 0.75 * chance[1])
    assert answer_probability(p, np.ones(100), np.zeros(4)) == 0.5  # no difference: a coin
    with pytest.raises(ValueError, match="diff"):
        answer_probability(p, w, np.array([np.nan, 0.0, 0.0, 0.0]))


def test_select_pair_takes_the_most_informative_fresh_pair():
    p = particles(500)
    w = np.full(500, 1 / 500)
    F = np.random.default_rng(2).uniform(size=(6, 4))
    pairs = np.stack(np.triu_indices(6, k=1), axis=1)
    info = answer_information(p, w, F[pairs[:, 0]] - F[pairs[:, 1]])
    best = tuple(pairs[np.argmax(info)])
    assert select_pair_information(p, w, F) == best
    second = tuple(pairs[np.argsort(-info)[1]])
    assert select_pair_information(p, w, F, asked=[best[::-1]]) == second  # asked pairs go last
    everything = [tuple(x) for x in pairs]
    assert select_pair_information(p, w, F, asked=everything) == best  # all asked: best again
    same = np.vstack([F[:2], F[:1]])  # rows 0 and 2 identical: that pair never comes first
    assert select_pair_information(p, w, same, asked=[(0, 1), (1, 2)]) in {(0, 1), (1, 2)}


def test_a_concentration_below_one_draws_directions_nearer_the_faces():
    uniform = draw_particles(4000, 4, np.random.default_rng(0))
    assert np.array_equal(
        uniform.thetas, draw_particles(4000, 4, np.random.default_rng(0), concentration=1.0).thetas
    )
    sparse = draw_particles(4000, 4, np.random.default_rng(0), concentration=0.5)
    assert np.allclose(sparse.directions.sum(axis=1), 1.0) and (sparse.directions >= 0).all()
    assert (sparse.directions < 0.05).mean() > 1.5 * (uniform.directions < 0.05).mean()


def test_expected_scores_average_the_normalised_utilities():
    p, F = particles(300), np.random.default_rng(7).uniform(size=(9, 4))
    w = np.random.default_rng(8).uniform(size=300)
    thetas, top_w, U = normalised_utilities(p, w, F, top=64)
    assert thetas.shape == (64, 4) and np.isclose(top_w.sum(), 1.0) and U.shape == (9, 64)
    assert np.allclose(U.min(axis=0), 0.0) and np.allclose(U.max(axis=0), 1.0)
    assert np.array_equal(expected_scores(p, w, F, top=64), U @ top_w)


def test_expected_scores_are_normalised_utilities_under_the_posterior():
    p = particles(300)
    F = np.random.default_rng(6).uniform(size=(9, 4))
    point = np.zeros(300)
    point[11] = 1.0
    v = F @ p.thetas[11]
    assert np.allclose(expected_scores(p, point, F), (v - v.min()) / (v.max() - v.min()))
    assert recommend_expected(p, point, F) == int(np.argmax(v))
    scores = expected_scores(p, np.full(300, 1 / 300), F, top=300)
    assert (scores >= 0).all() and (scores <= 1).all()
    dominated = np.vstack([F, F[0] - 0.1])  # worse in every feature than row 0
    assert recommend_expected(p, np.full(300, 1 / 300), dominated) != len(F)
    assert np.allclose(expected_scores(p, point, np.ones((3, 4))), 0.0)  # all equal: no NaN


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda p: posterior_weights(p, np.zeros((2, 3)), [1, 0]), r"diffs of shape \(T, 4\)"),
        (lambda p: posterior_weights(p, np.zeros((2, 4)), [1]), "2 answers|1 answers"),
        (lambda p: posterior_weights(p, np.full((1, 4), np.nan), [1]), "diffs must be finite"),
        (lambda p: select_pair_information(p, np.ones(len(p)) / len(p), np.zeros((1, 4))), "m >= 2 rows"),
        (lambda p: expected_scores(p, np.ones(len(p)) / len(p), np.zeros((0, 4))), "at least one row"),
        (lambda p: draw_particles(0, 4, np.random.default_rng(0)), "n >= 1 particles"),
        (lambda p: draw_particles(5, 4, np.random.default_rng(0), scales=(3.0, 1.0)), "0 < low <= high"),
        (
            lambda p: draw_particles(5, 4, np.random.default_rng(0), concentration=0.0),
            "concentration must be > 0",
        ),
    ],
)
def test_bad_input_is_explained(call, match):
    with pytest.raises(ValueError, match=match):
        call(particles(10))


def brute_quantile(column, w, q):
    """The smallest value whose total weight of values <= it reaches q of the total: a double loop."""
    for v in sorted(column):
        if sum(wi for x, wi in zip(column, w) if x <= v) >= q * sum(w) - 1e-12:
            return v
    raise AssertionError("unreachable: the largest value has all the weight")


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(0, 10_000))
def test_weighted_quantiles_match_a_brute_force_inverse_cdf(n, seed):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 6, size=(n, 3)).astype(float)  # ties on purpose
    w = rng.exponential(size=n) * (rng.uniform(size=n) < 0.8)
    w[0] += 0.1  # a positive total
    q = np.array([0.0, 0.1, 0.37, 0.5, 0.9, 1.0])
    got = weighted_quantiles(values, w, q)
    brute = [[brute_quantile(values[:, j], w, level) for j in range(3)] for level in q]
    assert np.array_equal(got, brute)


def test_weighted_quantiles_with_equal_weights_are_numpys_inverted_cdf():
    values = np.random.default_rng(0).normal(size=(101, 2))
    q = [0.1, 0.5, 0.9]
    assert np.array_equal(
        weighted_quantiles(values, np.ones(101), q), np.quantile(values, q, axis=0, method="inverted_cdf")
    )


def test_weighted_quantiles_reject_bad_input():
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        weighted_quantiles([[1.0]], [1.0], [1.5])
    with pytest.raises(ValueError, match="non-negative"):
        weighted_quantiles([[1.0], [2.0]], [1.0, -1.0], [0.5])
    with pytest.raises(ValueError, match="P weights"):
        weighted_quantiles([[1.0], [2.0]], [1.0], [0.5])


def test_share_quantiles_band_the_posterior_around_the_users_direction():
    p = particles(20000)
    theta = np.array([0.6, 0.1, 0.2, 0.1])
    user = SimulatedUser(theta, 10.0, np.random.default_rng(3))
    F = np.random.default_rng(4).uniform(size=(60, 4))
    pairs = np.random.default_rng(5).integers(60, size=(80, 2))
    w = posterior_weights(p, F[pairs[:, 0]] - F[pairs[:, 1]], [user.answer(F[a], F[b]) for a, b in pairs])
    prior = share_quantiles(p, np.ones(len(p)) / len(p))
    band = share_quantiles(p, w)
    assert band.shape == (3, 4) and (np.diff(band, axis=0) >= 0).all()
    assert (band[2] - band[0] < prior[2] - prior[0]).all()  # answers narrow every band
    assert band[0, 0] <= 0.6 <= band[2, 0] and np.argmax(band[1]) == 0
    assert np.array_equal(band, weighted_quantiles(p.directions, w, (0.1, 0.5, 0.9)))


def brute_confidence(p, w, F, index, tol, top):
    """Sum the weights of the top particles under which `index` scores within tol of the best: a loop."""
    keep = np.argsort(-w, kind="stable")[:top]
    total = sure = 0.0
    for j in keep:
        v = F @ p.thetas[j]
        u = (v - v.min()) / (v.max() - v.min()) if v.max() > v.min() else np.zeros_like(v)
        total += w[j]
        sure += w[j] * (u[index] >= u.max() - tol)
    return sure / total


@pytest.mark.parametrize("tol", [0.0, 0.02, 0.3])
def test_recommendation_confidence_matches_a_loop_over_particles(tol):
    p = particles(3000)
    rng = np.random.default_rng(7)
    F = rng.uniform(size=(12, 4))
    w = posterior_weights(p, rng.uniform(-1, 1, size=(6, 4)), [1.0, 0.0, 1.0, 0.5, 1.0, 1.0])
    for index in (0, 5, int(recommend_expected(p, w, F))):
        for top in (512, 3000):
            got = recommendation_confidence(p, w, F, index, tol, top)
            assert np.isclose(got, brute_confidence(p, w, F, index, tol, top))
    assert np.isclose(recommendation_confidence(p, w, F[:1], 0), 1.0)  # a single tree is the best
    assert np.isclose(recommendation_confidence(p, w, np.ones((3, 4)), 2), 1.0)  # all alike


def test_recommendation_confidence_grows_with_answers_and_rejects_bad_input():
    p = particles(20000)
    theta = np.array([0.25, 0.25, 0.5, 0.0])
    user = SimulatedUser(theta, 10.0, np.random.default_rng(3))
    F = np.random.default_rng(4).uniform(size=(30, 4))
    best = int(np.argmax(F @ theta))
    pairs = np.random.default_rng(5).integers(30, size=(400, 2))
    answers = [user.answer(F[a], F[b]) for a, b in pairs]
    diffs = F[pairs[:, 0]] - F[pairs[:, 1]]
    before = recommendation_confidence(p, np.ones(len(p)) / len(p), F, best)
    after = recommendation_confidence(p, posterior_weights(p, diffs, answers), F, best)
    assert before < 0.25 and after > 0.6  # the runner-up scores 0.841 to the best's 0.852
    with pytest.raises(ValueError, match="index must be a row of F"):
        recommendation_confidence(p, np.ones(len(p)), F, 30)
    with pytest.raises(ValueError, match="tol must be"):
        recommendation_confidence(p, np.ones(len(p)), F, 0, tol=-0.1)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 300), st.integers(-1, 305), st.booleans())
def test_heaviest_is_the_head_of_the_stable_sort(seed, n, top, ties):
    """`_heaviest` (partition, then sort the head) gives the first `top` of the stable full sort,
    ties (many equal weights, zeros) and `top` beyond the particles included."""
    rng = np.random.default_rng(seed)
    w = rng.choice([0.0, 1e-300, 0.25, 1.0], size=n) if ties else rng.random(n)
    assert np.array_equal(_heaviest(w, top), np.argsort(-w, kind="stable")[:top])
