"""The PASTEL loop: determinism, purity of propose/recommend, the estimators and the particle posterior
in the loop, pair choice and recommendation by each rule, the four ablation flags."""

import dataclasses

import numpy as np
import pytest

from pastel_lite import seeding
from pastel_lite.envs import POTHOLE
from pastel_lite.estimates import fit_estimates, recommend, select_pair, update
from pastel_lite.evaluate import AdaptiveConfig
from pastel_lite.evolve import EvolveConfig
from pastel_lite.oracles import get_oracle
from pastel_lite.pareto import pareto_front
from pastel_lite.pastel import (
    PastelConfig,
    check_answer,
    init_state,
    initial_estimates,
    propose,
    recommend_tree,
    run_pastel,
    step,
    weights,
)
from pastel_lite.population import Population, random_tree
from pastel_lite.posterior import log_likelihood, posterior_weights, recommend_expected
from pastel_lite.selection import select_pair_information
from pastel_lite.trees import Leaf, Split
from pastel_lite.users import SimulatedUser
from pastel_lite.viper import Dataset

THETA = np.array([0.5, 0.25, 0.25, 0.0])
CONFIG = PastelConfig(
    n_estimates=4,
    n_queries=6,
    evolve=EvolveConfig(population=6, elitism=2, generations=1),
    adaptive=AdaptiveConfig(n_min=4, rho=8),
    particles=2048,
)


@pytest.fixture(scope="module")
def pop() -> Population:
    """A tiny PotholeWorld Π0: leaves, one-split trees and random trees, with oracle-labelled states."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 50, size=(400, 1))
    dataset = Dataset(obs, get_oracle(POTHOLE).act(obs), np.ones(len(obs)))
    trees = [Leaf(0), Leaf(1), Leaf(2), Split(0, 20.0, Leaf(0), Leaf(1)), Split(0, 30.0, Leaf(2), Leaf(0))]
    while len(trees) < 12:
        tree = random_tree(POTHOLE, 3, np.array([0.0]), np.array([50.0]), rng)
        if tree not in trees:
            trees.append(tree)
    return Population(POTHOLE, tuple(trees), dataset)


def user(seed=1, beta=10.0):
    return SimulatedUser(THETA, beta, np.random.default_rng(seed))


class Always:
    """A person-like user who always clicks the same answer."""

    def __init__(self, o):
        self.o = o

    def answer(self, f_a, f_b):
        return self.o


def test_run_is_a_pure_function_of_config_and_seeds(pop):
    a, b = (run_pastel(POTHOLE, user(), CONFIG, seed=3, population=pop) for _ in range(2))
    assert a.tree == b.tree and a.state.candidates == b.state.candidates
    assert [r.pair for r in a.history] == [r.pair for r in b.history]
    assert np.array_equal(a.state.estimates, b.state.estimates)
    c = run_pastel(POTHOLE, user(), CONFIG, seed=4, population=pop)
    assert not np.array_equal(a.state.estimates, c.state.estimates)


def test_history_has_one_record_per_query(pop):
    result = run_pastel(POTHOLE, user(), CONFIG, seed=0, population=pop)
    assert [r.t for r in result.history] == list(range(1, 7))
    for r in result.history:
        assert r.answer in (0.0, 1.0) and r.estimates.shape == (4, 4) and r.seconds >= 0
        assert 0 <= r.recommendation < r.n_candidates and 1 <= r.front_size <= r.n_candidates
    assert result.index == result.history[-1].recommendation
    assert np.array_equal(result.features, result.state.F[result.index])


def test_paper_estimator_applies_eq8_to_every_estimate(pop):
    config = dataclasses.replace(CONFIG, estimator="sgd", nonnegative=False)
    state = init_state(POTHOLE, config, seed=0, population=pop)
    assert (state.estimates < 0).any()  # the paper's Xavier draws, unconstrained
    a, b = propose(state)
    after = step(state, (a, b), 1)
    assert np.allclose(after.estimates, update(state.estimates, state.F[a], state.F[b], 1, CONFIG.alpha))
    assert after.t == 1 and frozenset((a, b)) in after.asked and state.t == 0  # the old state is untouched
    clipped = step(
        init_state(POTHOLE, dataclasses.replace(config, nonnegative=True), seed=0, population=pop), (a, b), 1
    )
    start = np.abs(state.estimates)
    assert np.allclose(
        clipped.estimates, np.maximum(update(start, state.F[a], state.F[b], 1, CONFIG.alpha), 0)
    )


def test_anchored_estimator_refits_every_answer_so_far(pop):
    state = init_state(POTHOLE, CONFIG, seed=0, population=pop)
    assert (state.estimates >= 0).all() and CONFIG.estimator == "anchored" and CONFIG.nonnegative
    anchors, diffs, answers = state.estimates, [], []
    for o in (1, 0, 0.5):
        a, b = propose(state)
        diffs.append(state.F[a] - state.F[b])
        answers.append(o)
        state = step(state, (a, b), o)
        assert (state.estimates >= 0).all()
    # each step sees the whole answer log, not just the last answer
    assert np.allclose(
        state.estimates, fit_estimates(anchors, np.array(diffs), np.array(answers), CONFIG.prior_scale, True)
    )
    one = fit_estimates(anchors, np.array(diffs[-1:]), np.array(answers[-1:]), CONFIG.prior_scale, True)
    assert not np.allclose(state.estimates, one)


def test_unknown_estimator_is_explained():
    with pytest.raises(ValueError, match='estimator must be "anchored" or "sgd"'):
        PastelConfig(estimator="adam")
    with pytest.raises(ValueError, match="prior_scale must be > 0"):
        PastelConfig(prior_scale=0)


def test_propose_and_recommend_do_not_consume_randomness(pop):
    state = init_state(POTHOLE, dataclasses.replace(CONFIG, selection="random"), seed=0, population=pop)
    assert propose(state) == propose(state) and recommend_tree(state) == recommend_tree(state)


def test_pairs_come_from_the_front_by_eq7(pop):
    state = init_state(POTHOLE, dataclasses.replace(CONFIG, selection="cosine"), seed=0, population=pop)
    a, b = propose(state)
    front = list(state.front)
    i, k = select_pair(state.estimates, state.F[front], CONFIG.eta)
    assert (a, b) == (front[i], front[k])


def test_pairs_come_from_the_front_by_information_under_the_posterior(pop):
    plain = dataclasses.replace(
        CONFIG, distinct=False
    )  # pair choice without `distinct` (tests/test_distinct.py)
    state = run_pastel(POTHOLE, user(), plain, seed=0, population=pop).state  # 6 answers in
    front = list(state.front)
    asked = [tuple(front.index(c) for c in pair) for pair in state.asked if pair <= set(front)]
    i, k = select_pair_information(state.particles, weights(state), state.F[front], asked)
    assert propose(state) == (front[i], front[k])


def test_the_posterior_has_learnt_from_every_answer(pop):
    state = run_pastel(POTHOLE, user(), CONFIG, seed=0, population=pop).state
    pairs = np.array([r.pair for r in state.history])
    diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
    expected = posterior_weights(state.particles, diffs, [r.answer for r in state.history])
    assert np.allclose(weights(state), expected)
    assert not np.allclose(weights(state), 1 / CONFIG.particles)


def test_recommendation_by_expected_score_or_by_vote(pop):
    state = run_pastel(POTHOLE, user(), CONFIG, seed=0, population=pop).state
    front = state.front
    index, tree = recommend_tree(state)
    assert index == front[recommend_expected(state.particles, weights(state), state.F[front])]
    assert tree == state.candidates[index] and state.history[-1].recommendation == index
    voted = dataclasses.replace(state, config=dataclasses.replace(CONFIG, recommendation="vote"))
    vote = recommend(state.estimates, state.F[front], seeding.stream(state.seed, seeding.VOTE, state.t))
    assert recommend_tree(voted)[0] == front[vote]


def test_pairs_can_be_asked_about_the_direction_alone(pop):
    config = dataclasses.replace(CONFIG, distinct=False, selection="direction")
    result = run_pastel(POTHOLE, user(), config, seed=0, population=pop)
    state = result.state
    front = list(state.front)
    asked = [tuple(front.index(c) for c in pair) for pair in state.asked if pair <= set(front)]
    i, k = select_pair_information(state.particles, weights(state), state.F[front], asked, direction=True)
    assert propose(state) == (front[i], front[k])
    again = run_pastel(POTHOLE, user(), config, seed=0, population=pop)  # same config and seed, same run
    assert [r.pair for r in again.history] == [r.pair for r in result.history] and again.tree == result.tree
    plain = run_pastel(
        POTHOLE, user(), dataclasses.replace(config, selection="information"), seed=0, population=pop
    )
    assert [r.pair for r in plain.history] != [r.pair for r in result.history]  # the rule asks other pairs


def test_a_run_without_posterior_keeps_no_particles(pop):
    config = dataclasses.replace(CONFIG, selection="cosine", recommendation="vote")
    state = run_pastel(POTHOLE, user(), config, seed=0, population=pop).state
    assert state.particles is None and state.log_weights is None
    with pytest.raises(ValueError, match="keeps no particle posterior"):
        weights(state)


@pytest.mark.parametrize("selection", ["information", "cosine"])
def test_use_ea_false_never_adds_a_tree(pop, selection):
    config = dataclasses.replace(CONFIG, selection=selection)
    result = run_pastel(POTHOLE, user(), dataclasses.replace(config, use_ea=False), seed=0, population=pop)
    assert result.state.candidates == tuple(pop.trees) and result.state.populations == ()
    assert all(r.new_trees == 0 for r in result.history)
    # the flag has something to stop: on this tiny Π0 the EAs beat it under Eq. 7's answers
    # (information's pairs lead the estimates to leaves, which Π0 already holds)
    with_ea = run_pastel(
        POTHOLE, user(), dataclasses.replace(CONFIG, selection="cosine"), seed=0, population=pop
    )
    assert len(with_ea.state.candidates) > len(pop.trees)


def test_iterative_false_evolves_once_before_the_first_query(pop):
    config = dataclasses.replace(CONFIG, iterative=False)
    state = init_state(POTHOLE, config, seed=0, population=pop)
    plain = init_state(POTHOLE, CONFIG, seed=0, population=pop)
    assert state.populations != plain.populations  # one EA pass ran on the initial estimates
    result = run_pastel(POTHOLE, user(), config, seed=0, population=pop)
    assert result.state.candidates == state.candidates and result.state.populations == state.populations
    assert all(r.new_trees == 0 for r in result.history)


def test_pareto_false_selects_among_all_candidates(pop):
    state = init_state(POTHOLE, dataclasses.replace(CONFIG, pareto=False), seed=0, population=pop)
    assert len(state.front) < len(state.candidates)  # the flag has something to change
    i, k = select_pair_information(state.particles, weights(state), state.F)
    assert propose(state) == (i, k)
    cosine = dataclasses.replace(state, config=dataclasses.replace(CONFIG, pareto=False, selection="cosine"))
    assert propose(cosine) == select_pair(state.estimates, state.F, CONFIG.eta)


def test_random_selection_draws_fresh_front_pairs(pop):
    config = dataclasses.replace(CONFIG, selection="random", use_ea=False, n_queries=3)
    pairs = {run_pastel(POTHOLE, user(), config, seed=s, population=pop).history[0].pair for s in range(6)}
    assert len(pairs) > 1
    result = run_pastel(POTHOLE, user(), config, seed=0, population=pop)
    front = set(pareto_front(result.state.F).tolist())
    asked = [frozenset(r.pair) for r in result.history]
    assert len(set(asked)) == len(asked) and all(set(p) <= front for p in asked)


def test_a_user_who_always_answers_left_does_not_crash(pop):
    result = run_pastel(POTHOLE, Always(1), CONFIG, seed=0, population=pop)
    assert len(result.history) == CONFIG.n_queries
    tie = run_pastel(POTHOLE, Always(0.5), dataclasses.replace(CONFIG, use_ea=False), seed=0, population=pop)
    assert len(tie.history) == CONFIG.n_queries


@pytest.mark.parametrize("bad", [2, -1, 0.3, "left", float("nan")])
def test_answers_other_than_0_half_1_are_refused(pop, bad):
    with pytest.raises(ValueError, match="answer must be 1 .*0.5"):
        run_pastel(POTHOLE, Always(bad), CONFIG, seed=0, population=pop)
    assert check_answer(True) == 1.0 and check_answer(np.int64(0)) == 0.0


def test_a_skipped_question_is_spent_but_teaches_nothing(pop):
    state = init_state(POTHOLE, CONFIG, seed=0, population=pop)
    pair = propose(state)
    skipped = step(state, pair, None)
    assert skipped.t == 1 and np.isnan(skipped.history[-1].answer)
    np.testing.assert_array_equal(skipped.estimates, state.estimates)
    np.testing.assert_array_equal(skipped.log_weights, state.log_weights)
    assert frozenset(pair) in skipped.asked and propose(skipped) != pair  # the loop moves on
    answered = step(skipped, propose(skipped), 1.0)  # later answers learn as if the skip never was
    direct = step(state, propose(skipped), 1.0)
    np.testing.assert_allclose(answered.estimates, direct.estimates)
    result = run_pastel(POTHOLE, Always(None), CONFIG, seed=0, population=pop)
    assert len(result.history) == CONFIG.n_queries and all(np.isnan(r.answer) for r in result.history)
    np.testing.assert_array_equal(result.state.estimates, state.estimates)


def test_forgetting_discounts_every_earlier_answer_by_gamma_per_query(pop):
    config = dataclasses.replace(CONFIG, forget=0.8)
    state = init_state(POTHOLE, config, seed=0, population=pop)
    first = step(state, propose(state), 1.0)
    skipped = step(first, propose(first), None)  # a skip still ages the earlier answers
    second = step(skipped, propose(skipped), 0.0)
    pairs = [r.pair for r in second.history if not np.isnan(r.answer)]
    ll = [
        log_likelihood(second.particles, (second.F[a] - second.F[b])[None], [o])
        for (a, b), o in zip(pairs, (1.0, 0.0))
    ]
    np.testing.assert_allclose(second.log_weights, 0.8**2 * ll[0] + ll[1])
    diffs = np.array([second.F[a] - second.F[b] for a, b in pairs])
    anchors = initial_estimates(config, second.F.shape[1], 0)
    expected = fit_estimates(anchors, diffs, [1.0, 0.0], config.prior_scale, True, [0.8**2, 1.0])
    np.testing.assert_allclose(second.estimates, expected)
    plain = step(
        step(
            step(init_state(POTHOLE, CONFIG, seed=0, population=pop), first.history[0].pair, 1.0),
            skipped.history[1].pair,
            None,
        ),
        second.history[2].pair,
        0.0,
    )
    assert not np.allclose(plain.estimates, second.estimates)  # forgetting changed the fit
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="forget must be in"):
            PastelConfig(forget=bad)


def test_bad_pairs_and_configs_are_refused(pop):
    state = init_state(POTHOLE, CONFIG, seed=0, population=pop)
    with pytest.raises(ValueError, match="two different candidate indices"):
        step(state, (1, 1), 1)
    with pytest.raises(ValueError, match="two different candidate indices"):
        step(state, (0, len(state.candidates)), 1)
    with pytest.raises(ValueError, match='selection must be "information", "direction", "cosine"'):
        PastelConfig(selection="greedy")
    with pytest.raises(ValueError, match='recommendation must be "expected" or "vote"'):
        PastelConfig(recommendation="best")
    with pytest.raises(ValueError, match="particles must be at least 1"):
        PastelConfig(particles=0)
    assert PastelConfig().queries(POTHOLE) == 40 and PastelConfig().queries("CartPole-v1") == 20


def test_default_ea_runs_the_envs_generations_per_query(monkeypatch):
    cartpole = EvolveConfig(generations=1, mutation_weights=(0.4, 0.2, 0.2), group_rebuild=0.2)
    assert PastelConfig().ea("CartPole-v1") == cartpole  # 20 per run at T = 20; half the rebuilds in a group
    pothole = EvolveConfig(population=8, elitism=2, generations=1, theta_labels=0.5)  # half rebuilt for theta
    assert PastelConfig().ea(POTHOLE) == pothole
    assert CONFIG.ea("CartPole-v1") is CONFIG.evolve  # an explicit EA is used as given
    with pytest.raises(ValueError, match="MountainCar-v0"):
        PastelConfig().ea("MountainCar-v0")
    import pastel_lite.pastel as pastel

    calls, generation = [], pastel.generation

    def counting(*args, **kwargs):  # one call per generation of all N EAs
        calls.append(len(args[0]))
        return generation(*args, **kwargs)

    monkeypatch.setattr(pastel, "generation", counting)
    config = PastelConfig(n_estimates=2, n_queries=3, adaptive=AdaptiveConfig(n_min=4, rho=8), particles=256)
    result = run_pastel("CartPole-v1", SimulatedUser(THETA, 10.0, np.random.default_rng(0)), config, seed=0)
    assert calls == [2] * 3 and len(result.history) == 3  # the default: one generation per CartPole query
    calls.clear()
    run_pastel(
        "CartPole-v1",
        SimulatedUser(THETA, 10.0, np.random.default_rng(0)),
        dataclasses.replace(config, evolve=EvolveConfig(generations=3)),
        seed=0,
    )
    assert calls == [2] * 9  # an explicit EA's generations, after each of the 3 queries
