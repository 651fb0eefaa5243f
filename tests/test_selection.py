"""The pair rules and their tiers (`pastel_lite.selection`): each rule's scores agree with its pick,
the tiers order fresh, asked and identical pairs, and distinct pairs fall back front -> near -> all."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from pastel_lite import (
    classroom,
    estimates,
    pastel,
    pastel_config,
    pastel_state,
    seeding,
    selection as sel,
    session,
    session_replay,
    session_view,
    student_log,
)
from pastel_lite.distinct import Behaviour
from pastel_lite.posterior import answer_information, direction_information, draw_particles, posterior_weights
from pastel_lite.trees import Leaf, Split


def _rule(rule: str, d: int = 3, seed: int = 0, t: int = 2) -> sel.PairRule:
    rng = np.random.default_rng(seed)
    particles = draw_particles(500, d, rng)
    w = posterior_weights(particles, rng.uniform(-1, 1, size=(3, d)), [1.0, 0.0, 1.0])
    return sel.PairRule(rule, rng.uniform(0, 1, size=(4, d)), 1.0, particles, w, seed, t)


def _features(m: int = 6, d: int = 3, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0, 1, size=(m, d))


@pytest.mark.parametrize("rule", sel.RULES)
def test_each_rule_picks_the_lowest_scoring_pair_when_all_are_fresh(rule):
    r, F = _rule(rule), _features()
    pairs = np.stack(np.triu_indices(len(F), k=1), axis=1)
    scores = r.scores(F, pairs)
    assert scores.shape == (len(pairs),) and np.isfinite(scores).all()
    if rule != "random":  # random: a uniform draw, checked below
        assert r.select(F, ()) == tuple(pairs[int(np.argmin(scores))])
    assert r.select(F, ()) == r.select(F.copy(), ())  # the same rule, the same pick


def test_the_rules_scores_are_their_definitions():
    r, F = _rule("information"), _features()
    pairs = np.array([[0, 1], [2, 5]])
    info = answer_information(r.particles, r.weights, F[[0, 2]] - F[[1, 5]])
    np.testing.assert_array_equal(r.scores(F, pairs), -info)
    cosine = sel.PairRule("cosine", r.estimates, 0.5, None, None, 0, 0)
    np.testing.assert_array_equal(cosine.scores(F, pairs), estimates.diff_scores(r.estimates, F, pairs, 0.5))
    direction = sel.PairRule("direction", r.estimates, 1.0, r.particles, r.weights, 0, 0)
    np.testing.assert_array_equal(
        direction.scores(F, pairs), -direction_information(r.particles, r.weights, F[[0, 2]] - F[[1, 5]])
    )
    assert direction.select(F, [(0, 1)]) == sel.select_pair_information(
        r.particles, r.weights, F, [(0, 1)], direction=True
    )
    random = sel.PairRule("random", r.estimates, 1.0, None, None, seed=4, t=3)
    np.testing.assert_array_equal(
        random.scores(F, pairs), seeding.stream(4, seeding.RANDOM_PAIR, 3).random(2)
    )


def test_random_pairs_are_fresh_uniform_and_reproducible():
    asked = [p for p in itertools.combinations(range(4), 2) if p != (1, 3)]
    assert sel.select_pair_random(4, [p[::-1] for p in asked], np.random.default_rng(0)) == (1, 3)
    every = list(itertools.combinations(range(4), 2))
    assert sel.select_pair_random(4, every, np.random.default_rng(0)) in every  # all asked: any pair
    draws = [sel.select_pair_random(4, (), np.random.default_rng(s)) for s in range(600)]
    counts = np.array([draws.count(p) for p in every])
    assert counts.min() > 60  # 100 expected per pair out of 600
    assert draws == [sel.select_pair_random(4, (), np.random.default_rng(s)) for s in range(600)]


def test_tiers_put_fresh_pairs_first_then_asked_then_identical_rows():
    F = np.array([[0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])  # rows 0 and 1 identical
    pairs = np.array([[0, 1], [0, 2], [1, 2]])
    scores = np.array([-5.0, 1.0, 0.0])
    assert sel.lowest_fresh_pair(pairs, scores, F) == (1, 2)  # (0, 1) tells nothing
    assert sel.lowest_fresh_pair(pairs, scores, F, asked=[(2, 1)]) == (0, 2)
    assert sel.lowest_fresh_pair(pairs, scores, F, asked=[(1, 2), (0, 2)]) == (1, 2)  # asked beat identical
    with pytest.raises(ValueError, match="two different row indices"):
        sel.lowest_fresh_pair(pairs, scores, F, asked=[(0, 3)])


def test_the_pool_is_the_front_unless_it_is_one_tree_or_pareto_is_off():
    front = np.array([1, 3])
    assert sel.pair_pool(front, 5).tolist() == [1, 3]
    assert sel.pair_pool(front, 5, pareto=False).tolist() == list(range(5))
    assert sel.pair_pool(np.array([2]), 5).tolist() == list(range(5))


def test_distinct_pairs_fall_back_from_the_front_to_a_front_tree_then_to_all():
    states = np.linspace(0.0, 50.0, 501)[:, None]
    behaviour = Behaviour(states, n_actions=3)
    candidates = [Leaf(0), Leaf(1), Leaf(2), Split(0, 25.0, Leaf(0), Leaf(1))]
    F = np.array([[0.1, 0.9], [0.5, 0.5], [0.9, 0.1], [0.3, 0.3]])
    r = sel.PairRule("cosine", np.array([[1.0, 1.0], [0.5, 2.0]]), 1.0, None, None, 0, 0)

    def best(pairs):
        pairs = np.array(pairs)
        return tuple(int(c) for c in pairs[int(np.argmin(r.scores(F, pairs)))])

    pool = np.array([0, 1])
    assert sel.next_pair(r, F, pool, set(), behaviour, candidates) == (0, 1)  # the front's only pair
    asked = {frozenset((0, 1))}
    near = [(0, 2), (0, 3), (1, 2), (1, 3)]  # a front tree against any other
    assert sel.next_pair(r, F, pool, asked, behaviour, candidates) == best(near)
    asked |= {frozenset(p) for p in near}
    assert sel.next_pair(r, F, pool, asked, behaviour, candidates) == (2, 3)  # the last one left
    asked |= {frozenset((2, 3))}
    assert sel.next_pair(r, F, pool, asked, behaviour, candidates) == r.select(F[pool], [(0, 1)])
    assert sel.next_pair(r, F, pool, set()) == (0, 1)  # without a behaviour: the pool's pairs


def test_moved_names_are_the_same_objects_in_their_old_modules():
    for name in ("select_pair", "pair_scores", "diff_scores", "lowest_fresh_pair"):
        assert getattr(estimates, name) is getattr(sel, name)
    for name in ("PastelConfig", "PAPER_QUERIES", "GENERATIONS_PER_QUERY"):
        assert getattr(pastel, name) is getattr(pastel_config, name)
    for name in ("PastelState", "QueryRecord", "PastelResult", "User", "check_answer", "weights"):
        assert getattr(pastel, name) is getattr(pastel_state, name)
    for name in ("StudentLog", "Trail", "replay_log", "posterior_of", "read_student", "STATUSES"):
        assert getattr(classroom, name) is getattr(student_log, name)
    assert session.left_is_a is session_view.left_is_a
    assert issubclass(session.LabelingSession, session_replay.SessionReplay)
    assert issubclass(session.LabelingSession, session_view.SessionView)
