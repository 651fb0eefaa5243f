"""The satisficer model beside the weighers' posterior: `pastel_lite.satisficing` and its use in the
PASTEL loop's recommendation (`PastelConfig.satisficers`)."""

import dataclasses

import numpy as np
import pytest

from pastel_lite.envs import POTHOLE
from pastel_lite.log_checks import config_from_dict
from pastel_lite.pastel import (
    PastelConfig,
    ask,
    init_state,
    model_picks,
    propose,
    recommend_tree,
    run_pastel,
    satisficer_odds,
    step,
    weights,
)
from pastel_lite.population import load_population
from pastel_lite.posterior import (
    draw_particles,
    log_likelihood as particle_log_likelihood,
    recommend_expected,
    recommendation_confidence,
)
from pastel_lite.satisficing import (
    LAPSES,
    THRESHOLDS,
    LikeliestRule,
    answer_chances,
    best_probability,
    expected_shares,
    likeliest_rule,
    log_evidence,
    log_likelihood,
    log_odds,
    prefers,
    recommend_satisficing,
    rules,
)
from pastel_lite.users import LexicographicUser, SimulatedUser
from tests.test_pastel import CONFIG as LOOP_CONFIG

RULES = rules(4)


def _answers(person, F, n, rng):
    """`n` random pairs of rows of `F` and `person`'s answers on them."""
    pairs = [tuple(rng.choice(len(F), 2, replace=False)) for _ in range(n)]
    return pairs, [float(person.answer(F[a], F[b])) for a, b in pairs]


def _rule_log_weights(F, pairs, answers):
    return sum(log_likelihood(RULES, F[a], F[b], o) for (a, b), o in zip(pairs, answers))


def test_the_prior_holds_every_rule_once_per_lapse():
    assert len(RULES) == 4 * len(THRESHOLDS) * 3 * len(LAPSES)
    assert (RULES.first != RULES.last).all()
    assert len(RULES.representative) == len(RULES) // len(LAPSES)
    rep = RULES.representative[RULES.key]  # every rule's representative shares its (first, bar, last)
    for column in (RULES.first, RULES.threshold, RULES.last):
        np.testing.assert_array_equal(column[rep], column)
    with pytest.raises(ValueError, match="at least 2 features"):
        rules(1)


def test_a_rule_prefers_the_tree_that_alone_passes_then_the_more_of_its_last_feature():
    rule = (RULES.first == 0) & np.isclose(RULES.threshold, 0.5) & (RULES.last == 1)
    p = lambda a, b: prefers(RULES, np.array(a), np.array(b))[rule]  # noqa: E731
    assert (p([0.6, 0.0, 0, 0], [0.4, 1.0, 0, 0]) == 1.0).all()  # only a passes the bar
    assert (p([0.6, 0.2, 0, 0], [0.9, 0.3, 0, 0]) == 0.0).all()  # both pass: more of feature 1 wins
    assert (p([0.1, 0.3, 0, 0], [0.2, 0.3, 0, 0]) == 0.5).all()  # neither passes, feature 1 equal
    with pytest.raises(ValueError, match="features"):
        prefers(RULES, np.zeros(3), np.zeros(3))


def test_the_shares_of_a_single_rule_are_the_lexicographic_users_own():
    rng = np.random.default_rng(0)
    F = rng.random((25, 4))
    row = int(np.flatnonzero((RULES.first == 2) & np.isclose(RULES.threshold, 0.3) & (RULES.last == 0))[0])
    log_weights = np.full(len(RULES), -1e9)  # all the weight on one rule
    log_weights[row] = 0.0
    person = LexicographicUser([(2, 0.3)], last=0)
    expected = [person.preference(f, F).mean() for f in F]
    np.testing.assert_allclose(expected_shares(RULES, log_weights, F), expected)
    assert recommend_satisficing(RULES, log_weights, F) == int(np.argmax(expected))


def test_a_satisficers_answers_point_to_its_rule_and_beat_the_weighers():
    rng = np.random.default_rng(1)
    F = rng.random((60, 4))
    person = LexicographicUser([(1, 0.62)], last=3)
    pairs, answers = _answers(person, F, 40, rng)
    lw = _rule_log_weights(F, pairs, answers)
    best = int(np.argmax(lw))
    assert (RULES.first[best], RULES.last[best], RULES.lapse[best]) == (1, 3, LAPSES[0])
    np.testing.assert_array_equal([prefers(RULES, F[a], F[b])[best] for a, b in pairs], answers)
    passing = F[:, 1] >= 0.62
    particles = draw_particles(4096, 4, np.random.default_rng(2))
    diffs = np.array([F[a] - F[b] for a, b in pairs])
    particle_lw = particle_log_likelihood(particles, diffs, answers)
    assert log_odds(lw, particle_lw, 0.1) > 3.0
    chosen = recommend_satisficing(RULES, lw, F)
    assert passing[chosen] and F[chosen, 3] == F[passing, 3].max()  # its favourite of the 60


def test_a_weighers_answers_beat_the_satisficers():
    rng = np.random.default_rng(3)
    F = rng.random((60, 4))
    person = SimulatedUser(np.array([0.4, 0.3, 0.2, 0.1]), 10.0, np.random.default_rng(4))
    pairs, answers = _answers(person, F, 40, rng)
    particles = draw_particles(4096, 4, np.random.default_rng(2))
    diffs = np.array([F[a] - F[b] for a, b in pairs])
    odds = log_odds(
        _rule_log_weights(F, pairs, answers), particle_log_likelihood(particles, diffs, answers), 0.1
    )
    assert (
        odds < 0.0
    )  # 40 noisy answers barely tell the two apart (evidence ~e^1.3 for rules); the prior 1:9 decides


def test_evidence_odds_and_answers_are_checked():
    assert log_evidence(np.log([0.5, 0.25, 0.25])) == pytest.approx(np.log(1 / 3))
    assert log_odds(np.zeros(3), np.zeros(5), 0.5) == 0.0  # no answers yet: the prior odds
    assert log_odds(np.zeros(3), np.zeros(5), 0.1) == pytest.approx(np.log(1 / 9))
    with pytest.raises(ValueError, match="prior"):
        log_odds(np.zeros(3), np.zeros(5), 1.0)
    with pytest.raises(ValueError, match="1, 0 or 0.5"):
        log_likelihood(RULES, np.zeros(4), np.ones(4), 0.7)
    with pytest.raises(ValueError, match="at least one"):
        log_evidence(np.zeros(0))
    with pytest.raises(ValueError, match="one log-weight per rule"):
        expected_shares(RULES, np.zeros(3), np.zeros((2, 4)))


# --- in the PASTEL loop --------------------------------------------------------------------------

CONFIG = dataclasses.replace(LOOP_CONFIG, n_queries=20)  # test_pastel's small loop, 20 answers


@pytest.fixture(scope="module")
def satisficed():
    """A PotholeWorld run answered by a satisficer with the satisficer model (stepped by hand, the odds
    before each question kept), and the same run without the model."""
    person = LexicographicUser([(1, 0.9)], last=0)  # simple enough, then the highest return
    population = load_population(POTHOLE)
    state, odds = init_state(POTHOLE, CONFIG, 0, population), []
    for _ in range(CONFIG.n_queries):
        odds.append(satisficer_odds(state))
        picks = model_picks(state)
        a, b = propose(state)
        state = step(state, (a, b), ask(person, state.F, state.candidates, a, b))
        odds[-1] = (odds[-1], picks, (a, b))
    off = run_pastel(
        POTHOLE, person, dataclasses.replace(CONFIG, satisficers=0.0), seed=0, population=population
    )
    return person, state, odds, off


def test_nothing_changes_while_the_weighers_explain_the_answers_better(satisficed):
    _, on, odds, off = satisficed
    ahead = [t for t, (o, _, _) in enumerate(odds) if o > 0.0]
    assert ahead, "the satisficers never got ahead"
    first = ahead[0]
    assert first > 0 and [r.pair for r in on.history[:first]] == [r.pair for r in off.history[:first]]
    assert [r.recommendation for r in on.history[: first - 1]] == [
        r.recommendation for r in off.history[: first - 1]
    ]
    assert off.state.rule_log_weights is None
    with pytest.raises(ValueError, match="no satisficer model"):
        satisficer_odds(off.state)


def test_the_two_picks_are_asked_against_each_other(satisficed):
    _, _, odds, _ = satisficed
    asked, checked = set(), 0
    for o, picks, pair in odds:
        if o > 0.0 and picks[0] != picks[1] and frozenset(picks) not in asked:
            assert pair == picks  # the person's own answer decides between the two picks
            checked += 1
        asked.add(frozenset(pair))
    assert checked >= 1


def test_a_satisficer_gets_a_tree_it_prefers(satisficed):
    person, state, _, off = satisficed
    assert satisficer_odds(state) > 0.0
    index = recommend_tree(state)[0]
    weigher, satisficer = model_picks(state)
    assert index in (weigher, satisficer) and index != off.index
    assert person.preference(state.F[index], off.features[None])[0] == 1.0  # the satisficer prefers it


def test_the_rules_learnt_from_every_answer(satisficed):
    _, state, _, _ = satisficed
    expected = sum(
        log_likelihood(rules(4), state.F[a], state.F[b], r.answer) for r in state.history for a, b in [r.pair]
    )
    np.testing.assert_allclose(state.rule_log_weights, expected)


def test_a_weighers_run_recommends_as_before():
    person = SimulatedUser(np.array([0.5, 0.25, 0.25, 0.0]), 10.0, np.random.default_rng(1))
    state = run_pastel(POTHOLE, person, CONFIG, seed=0).state
    assert satisficer_odds(state) < 0.0
    front = state.front
    assert (
        recommend_tree(state)[0] == front[recommend_expected(state.particles, weights(state), state.F[front])]
    )


def test_the_prior_is_checked_and_old_logs_keep_no_model():
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="satisficers must be in"):
            PastelConfig(satisficers=bad)
    assert not PastelConfig(recommendation="vote").uses_satisficers
    assert PastelConfig().uses_satisficers
    legacy = {k: v for k, v in dataclasses.asdict(PastelConfig()).items() if k != "satisficers"}
    assert config_from_dict(PastelConfig, legacy).satisficers == 0.0


def test_the_likeliest_rule_names_the_satisficers_features_and_brackets_its_bar():
    rng = np.random.default_rng(1)
    F = rng.random((60, 4))
    pairs, answers = _answers(LexicographicUser([(1, 0.62)], last=3), F, 40, rng)
    rule = likeliest_rule(RULES, _rule_log_weights(F, pairs, answers))
    assert (rule.first, rule.last) == (1, 3) and 0.5 < rule.share <= 1.0
    asked = np.unique([F[i, 1] for pair in pairs for i in pair])
    below, above = asked[asked < 0.62].max(), asked[asked >= 0.62].min()
    assert below - 0.01 <= rule.low <= rule.high <= above + 0.01  # between the asked values around the bar
    with pytest.raises(ValueError, match="one log-weight per rule"):
        likeliest_rule(RULES, np.zeros(3))


def test_answer_chances_are_the_rules_answers_with_their_slips():
    rng = np.random.default_rng(3)
    a, b = rng.random(4), rng.random(4)
    q, p = answer_chances(RULES, a, b), prefers(RULES, a, b)
    assert np.array_equal(q, np.select([p == 1.0, p == 0.0], [1.0 - RULES.lapse, RULES.lapse], 0.5))
    for o in (0.0, 0.5, 1.0):
        assert np.array_equal(log_likelihood(RULES, a, b, o), o * np.log(q) + (1.0 - o) * np.log1p(-q))


def _brute_best_probability(F, log_weights, index, tol, top):
    """`best_probability` by a loop over the distinct rules and the rows they compare."""
    w = np.exp(log_weights - log_weights.max())
    merged = {}
    for k in range(len(RULES)):
        key = (RULES.first[k], RULES.threshold[k], RULES.last[k])
        merged[key] = merged.get(key, 0.0) + w[k]
    heaviest = sorted(merged.items(), key=lambda item: -item[1])[:top]  # ties: first seen first
    total = sum(weight for _, weight in heaviest)
    sure = 0.0
    for (first, bar, last), weight in heaviest:
        mine = F[index, first] >= bar
        beaten = any(
            (F[j, first] >= bar and not mine)
            or ((F[j, first] >= bar) == mine and F[j, last] > F[index, last] + tol)
            for j in range(len(F))
        )
        sure += 0.0 if beaten else weight / total
    return sure


@pytest.mark.parametrize("tol", [0.0, 0.02, 0.2])
def test_best_probability_matches_a_loop_over_rules(tol):
    rng = np.random.default_rng(4)
    F = rng.random((12, 4))
    pairs, answers = _answers(LexicographicUser([(2, 0.5)], last=0), F, 15, rng)
    lw = _rule_log_weights(F, pairs, answers)
    for index in range(len(F)):
        for top in (1, 40, len(RULES)):
            assert best_probability(RULES, lw, F, index, tol, top) == pytest.approx(
                _brute_best_probability(F, lw, index, tol, top)
            )
    best = recommend_satisficing(RULES, lw, F)
    assert best_probability(RULES, lw, F, best, tol) > best_probability(
        RULES, lw, F, int(np.argmin(F[:, 0])), tol
    )
    assert best_probability(RULES, lw, F[:1], 0, tol) == pytest.approx(1.0)  # a single tree is the best
    with pytest.raises(ValueError, match="index must be a row"):
        best_probability(RULES, lw, F, 12)
    with pytest.raises(ValueError, match="tol must be"):
        best_probability(RULES, lw, F, 0, -0.1)
    with pytest.raises(ValueError, match="one log-weight per rule"):
        best_probability(RULES, lw[:3], F, 0)


def test_the_view_says_which_rule_the_answers_fit_once_it_leads():
    from pastel_lite.belief_view import Belief, belief_html

    names = ("return", "simplicity", "steadiness", "slow_lane_share")
    base = dict(
        mean=np.full(4, 0.25),
        band=np.zeros((2, 4)),
        estimates=np.zeros((2, 4)),
        score=0.9,
        confidence=0.5,
        bits=0.3,
    )
    rule = LikeliestRule(first=1, last=0, low=0.88, high=0.9, share=0.7)
    leading = belief_html(Belief(**base, satisficer_odds=3.0, rule=rule), names, False)
    assert "fit a rule better than weights (odds 20 : 1)" in leading
    assert "simplicity at least 0.88-0.90, then the most return" in leading
    for odds in (None, -1.0):
        assert "fit a rule" not in belief_html(Belief(**base, satisficer_odds=odds, rule=rule), names, False)


def test_the_labelling_view_shows_the_rule_and_its_pick_once_the_satisficers_lead(tmp_path):
    from pastel_lite.session import LabelingSession
    from pastel_lite.widgets import comparison_widget

    person = LexicographicUser([(1, 0.9)], last=0)
    config = dataclasses.replace(PastelConfig.quick(), n_queries=30)
    session = LabelingSession(POTHOLE, tmp_path / "satisficer.jsonl", seed=0, config=config)
    for _ in range(19):
        f_left, f_right = session.pair_features
        session.answer("left" if person.answer(f_left, f_right) == 1.0 else "right")
    assert satisficer_odds(session.state) > 0.0
    view = comparison_widget(session)
    assert "simplicity at least" in view.plot.value and "then the most return" in view.plot.value
    assert "by the rule your answers fit, better than" in view.recommended.value
    b, state = view.belief, session.state
    front = list(state.front)
    index = front.index(recommend_tree(state)[0])
    lead = 1.0 / (1.0 + np.exp(-b.satisficer_odds))
    rules_sure = best_probability(rules(4), state.rule_log_weights, state.F[front], index, 0.02)
    weights_sure = recommendation_confidence(state.particles, weights(state), state.F[front], index, 0.02)
    assert b.confidence == pytest.approx((1 - lead) * weights_sure + lead * rules_sure)
    assert rules_sure > weights_sure  # the rule's pick, judged by the rule
    assert f"{100 * b.confidence:.0f} %" in view.plot.value
    assert "the sureness above weighs both views by these odds" in view.plot.value
    assert view.belief.rule_share == pytest.approx(
        expected_shares(rules(4), session.state.rule_log_weights, session.state.F[session.state.front])[
            int(np.flatnonzero(session.state.front == recommend_tree(session.state)[0])[0])
        ]
    )
    session.close()
