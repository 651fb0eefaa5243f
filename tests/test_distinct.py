"""Pairs a person can tell apart: behaviour cache, merging alike trees, eligible pairs, and the loop."""

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from pastel_lite.distinct import (
    MIN_GAP,
    MIN_SHARE,
    Behaviour,
    eligible_pairs,
    indistinguishable,
    person_states,
    representatives,
    simplest_first,
)
from pastel_lite.envs import POTHOLE
from pastel_lite.evaluate import AdaptiveConfig
from pastel_lite.evolve import EvolveConfig
from pastel_lite.oracles import get_oracle
from pastel_lite.pastel import PastelConfig, init_state, propose, recommend_tree, run_pastel, step, weights
from pastel_lite.population import Population, random_tree
from pastel_lite.posterior import answer_information, direction_information
from pastel_lite.session import LabelingSession
from pastel_lite.trees import Leaf, Split, act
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
STATES = np.linspace(0.0, 50.0, 10_001)[:, None]  # PotholeWorld's x, every 0.005
LANE = Split(0, 44.0, Split(0, 40.85, Leaf(0), Leaf(1)), Leaf(0))
TWIN = Split(0, 44.01, Split(0, 40.85, Leaf(0), Leaf(1)), Leaf(0))  # acts differently on x in (44, 44.01]
BIGGER_TWIN = Split(0, 44.0, Split(0, 40.85, Leaf(0), Split(0, 1.0, Leaf(1), Leaf(1))), Leaf(0))


def behaviour() -> Behaviour:
    return Behaviour(STATES, n_actions=3)


@pytest.fixture(scope="module")
def pop() -> Population:
    """A tiny PotholeWorld Π0 with two near-duplicates of one lane plan, and oracle-labelled states."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(0, 50, size=(400, 1))
    dataset = Dataset(obs, get_oracle(POTHOLE).act(obs), np.ones(len(obs)))
    trees = [
        Leaf(0),
        Leaf(1),
        Leaf(2),
        Split(0, 20.0, Leaf(0), Leaf(1)),
        Split(0, 30.0, Leaf(2), Leaf(0)),
        LANE,
        TWIN,
    ]
    while len(trees) < 12:
        tree = random_tree(POTHOLE, 3, np.array([0.0]), np.array([50.0]), rng)
        if tree not in trees:
            trees.append(tree)
    return Population(POTHOLE, tuple(trees), dataset)


def user(seed=1):
    return SimulatedUser(THETA, 10.0, np.random.default_rng(seed))


def test_person_states_take_every_kth_state_in_order():
    obs = np.arange(20_000.0)[:, None]
    states = person_states(obs)
    assert states.shape == (2000, 1) and np.array_equal(states[:, 0], np.arange(0, 20_000, 10))
    assert len(person_states(obs[:1999])) == 1999 and len(person_states(obs[:2001])) == 1001
    with pytest.raises(ValueError, match=r"shape \(s, obs_dim\)"):
        person_states(np.zeros(5))
    with pytest.raises(ValueError, match="at least 1 state"):
        person_states(obs, n=0)


def test_behaviour_acts_like_the_tree_and_caches_each_tree_once():
    b = behaviour()
    trees = [LANE, Leaf(2), LANE]
    A = b.actions(trees)
    assert A.shape == (3, len(STATES))
    for tree, row in zip(trees, A):
        assert np.array_equal(row, act(tree, STATES))
    assert "2 trees cached" in repr(b)
    D = b.disagreement([LANE, TWIN], [Leaf(0), LANE])
    by_hand = [[np.mean(act(x, STATES) != act(y, STATES)) for y in (Leaf(0), LANE)] for x in (LANE, TWIN)]
    assert np.allclose(D, by_hand)
    with pytest.raises(ValueError, match="outside 0..1"):
        Behaviour(STATES, n_actions=2).actions([Leaf(2)])
    with pytest.raises(ValueError, match="n_actions must be at least 1"):
        Behaviour(STATES, n_actions=0)


def test_identical_behaviour_merges_and_the_simpler_survives():
    b = behaviour()
    trees = [BIGGER_TWIN, Leaf(1), LANE]  # BIGGER_TWIN acts exactly like LANE, with one more leaf
    assert b.disagreement([BIGGER_TWIN], [LANE])[0, 0] == 0.0
    assert representatives(b, trees).tolist() == [2, 1, 2]
    # equally simple trees: the earlier candidate stands for both
    assert representatives(b, [TWIN, LANE], order=[7, 3]).tolist() == [1, 1]
    assert simplest_first([BIGGER_TWIN, Leaf(1), LANE]).tolist() == [1, 2, 0]


def test_a_near_duplicate_threshold_is_merged_but_a_real_difference_is_not():
    b = behaviour()
    assert 0 < b.disagreement([LANE], [TWIN])[0, 0] < MIN_SHARE
    assert representatives(b, [LANE, TWIN]).tolist() == [0, 0]
    moved = Split(0, 46.0, Split(0, 40.85, Leaf(0), Leaf(1)), Leaf(0))  # 4 % of the road apart
    assert b.disagreement([LANE], [moved])[0, 0] > MIN_SHARE
    assert representatives(b, [LANE, moved]).tolist() == [0, 1]
    assert indistinguishable(b, LANE, TWIN, [0.1, 0.2, 0.3, 0.4], [0.9, 0.2, 0.3, 0.4])
    assert indistinguishable(b, LANE, moved, [0.1, 0.2, 0.3, 0.4], [0.1 + MIN_GAP, 0.2, 0.3, 0.4])
    assert not indistinguishable(b, LANE, moved, [0.1, 0.2, 0.3, 0.4], [0.2, 0.2, 0.3, 0.4])


def test_eligible_pairs_skip_alike_trees_close_features_and_asked_candidates():
    b = behaviour()
    candidates = [Leaf(0), Leaf(1), Leaf(2), LANE, TWIN]
    F = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.5, 1.0, 0.0, 0.0],
            [0.5 + MIN_GAP / 2, 1.0, 0.0, 0.0],
            [0.9, 0.8, 0.1, 0.0],
            [0.95, 0.8, 0.1, 0.0],
        ]
    )
    pairs = eligible_pairs(b, candidates, F, range(5))
    # TWIN stands behind LANE (same leaves and depth, later candidate); Leaf(1) vs Leaf(2) is too close
    assert pairs.tolist() == [[0, 1], [0, 2], [0, 3], [1, 3], [2, 3]]
    # asking (0, TWIN) also uses up (0, LANE): TWIN acts alike with LANE
    after = eligible_pairs(b, candidates, F, range(5), asked={frozenset((0, 4))})
    assert after.tolist() == [[0, 1], [0, 2], [1, 3], [2, 3]]
    every = [frozenset(p) for p in itertools.combinations(range(5), 2)]
    assert eligible_pairs(b, candidates, F, range(5), asked=every).shape == (0, 2)
    assert eligible_pairs(b, candidates, F, [3, 4]).shape == (0, 2)  # one candidate left
    with pytest.raises(ValueError, match="one row per candidate"):
        eligible_pairs(b, candidates, F[:4], range(4))
    with pytest.raises(ValueError, match=r"candidate indices in 0..4"):
        eligible_pairs(b, candidates, F, [0, 5])
    with pytest.raises(ValueError, match="asked pairs must hold two candidate indices"):
        eligible_pairs(b, candidates, F, range(5), asked=[(0, 9)])


def _information(config):
    """The pair information the config's posterior rule asks by."""
    return direction_information if config.selection == "direction" else answer_information


def test_propose_asks_the_most_informative_eligible_front_pair(pop):
    config = dataclasses.replace(CONFIG, n_queries=2)
    state = run_pastel(POTHOLE, user(), config, seed=0, population=pop).state  # 2 answers in
    pairs = eligible_pairs(state.behaviour, state.candidates, state.F, state.front, state.asked)
    assert len(pairs) >= 2  # a choice to make
    info = _information(config)(state.particles, weights(state), state.F[pairs[:, 0]] - state.F[pairs[:, 1]])
    assert propose(state) == tuple(pairs[int(np.argmax(info))])


@pytest.mark.parametrize("selection", ["information", "cosine", "random"])
def test_a_long_run_never_asks_a_pair_twice_nor_one_a_person_cannot_tell_apart(pop, selection):
    config = dataclasses.replace(CONFIG, n_queries=30, selection=selection)
    state = run_pastel(POTHOLE, user(), config, seed=0, population=pop).state
    judge = Behaviour(person_states(pop.dataset.obs), 3)
    asked = [r.pair for r in state.history]
    assert len({frozenset(p) for p in asked}) == len(asked) == 30
    for n, (a, b) in enumerate(asked):
        ta, tb = state.candidates[a], state.candidates[b]
        assert not indistinguishable(judge, ta, tb, state.F[a], state.F[b])
        for c, d in asked[:n]:  # nor the same two behaviours again
            alike = judge.disagreement([ta, tb], [state.candidates[c], state.candidates[d]]) < MIN_SHARE
            assert not ((alike[0, 0] and alike[1, 1]) or (alike[0, 1] and alike[1, 0]))
    # the run outgrew the front's pairs: some came from all candidates
    assert any(not set(p) <= set(r_front) for p, r_front in zip(asked[1:], _fronts(pop, config, asked)))


def test_once_the_front_is_used_up_a_front_tree_meets_another_candidate(pop):
    config = dataclasses.replace(CONFIG, use_ea=False, n_queries=6)
    state = run_pastel(POTHOLE, user(), config, seed=0, population=pop).state
    front = state.front.tolist()
    assert len(eligible_pairs(state.behaviour, state.candidates, state.F, front, state.asked)) == 0
    every_row = range(len(state.candidates))
    everyone = eligible_pairs(state.behaviour, state.candidates, state.F, every_row, state.asked)
    near = everyone[np.isin(everyone, front).any(axis=1)]
    assert 0 < len(near) < len(everyone)  # the rule has a choice to make at both stages
    info = _information(config)(state.particles, weights(state), state.F[near[:, 0]] - state.F[near[:, 1]])
    assert propose(state) == tuple(near[int(np.argmax(info))])


def _fronts(pop, config, asked):
    """The front before each query after the first, replayed from the asked pairs."""
    state, fronts = init_state(POTHOLE, config, seed=0, population=pop), []
    u = user()
    for a, b in asked[:-1]:
        state = step(state, (a, b), u.answer(state.F[a], state.F[b]))
        fronts.append(state.front.tolist())
    return fronts


def test_when_every_eligible_pair_is_used_the_least_bad_pair_is_asked(pop):
    small = Population(POTHOLE, (Leaf(0), Leaf(1), LANE), pop.dataset)
    config = dataclasses.replace(CONFIG, use_ea=False, n_queries=5)
    state = init_state(POTHOLE, config, seed=0, population=small)
    eligible = eligible_pairs(state.behaviour, state.candidates, state.F, range(3))
    result = run_pastel(POTHOLE, user(), config, seed=0, population=small)
    asked = [frozenset(r.pair) for r in result.history]
    assert len(asked) == 5 and 1 <= len(eligible) <= 3
    assert set(asked[: len(eligible)]) == {frozenset(p) for p in eligible.tolist()}  # eligible first


def test_same_seed_same_pairs_and_a_replay_proposes_the_same(pop):
    runs = [run_pastel(POTHOLE, user(), CONFIG, seed=2, population=pop) for _ in range(2)]
    assert [r.pair for r in runs[0].history] == [r.pair for r in runs[1].history]
    # replay: init_state + propose/step twice, answers taken from the first run
    for _ in range(2):
        state = init_state(POTHOLE, CONFIG, seed=2, population=pop)
        for record in runs[0].history:
            assert propose(state) == record.pair
            state = step(state, record.pair, record.answer)
        assert recommend_tree(state)[0] == runs[0].index


def test_the_recommendation_does_not_depend_on_the_flag(pop):
    state = run_pastel(POTHOLE, user(), CONFIG, seed=0, population=pop).state
    plain = dataclasses.replace(state, config=dataclasses.replace(CONFIG, distinct=False))
    assert recommend_tree(state) == recommend_tree(plain)


def test_undo_and_resume_replay_a_distinct_session_exactly(tmp_path: Path):
    config = dataclasses.replace(PastelConfig.quick(), n_queries=4)
    assert config.distinct
    path = tmp_path / "s.jsonl"
    session = LabelingSession(POTHOLE, path, seed=1, config=config)
    pairs = []
    for choice in ("left", "right", "left"):
        pairs.append(session.pair_index)
        session.answer(choice)
    session.undo()
    assert session.pair_index == pairs[-1]
    session.answer("same")
    resumed = LabelingSession.resume(path)
    assert resumed.pair_index == session.pair_index and resumed.state.asked == session.state.asked
    assert [a.pair for a in resumed.history] == [a.pair for a in session.history]
    assert len({frozenset(a.pair) for a in session.history}) == 3
