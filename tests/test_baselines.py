"""RDPS duels by the rules; the VIPER baseline is the best-return VIPER tree, independent of theta."""

import json

import numpy as np
import pytest

from pastel_lite import seeding
from pastel_lite.baselines import rdps, viper_baseline, viper_trees
from pastel_lite.data_files import shipped
from pastel_lite.envs import POTHOLE
from pastel_lite.evaluate import Evaluator
from pastel_lite.population import Population
from pastel_lite.tree_formats import from_json
from pastel_lite.trees import Leaf, Split, depth
from pastel_lite.users import SimulatedUser
from pastel_lite.viper import Dataset, best_by_return, viper

TREES = (Leaf(0), Leaf(1), Leaf(2), Split(0, 20.0, Leaf(0), Leaf(1)), Split(0, 30.0, Leaf(2), Leaf(0)))


@pytest.fixture(scope="module")
def pop():
    return Population(POTHOLE, TREES, Dataset(np.zeros((1, 1)), np.zeros(1, int), np.ones(1)))


class Always:
    def __init__(self, o):
        self.o, self.calls = o, 0

    def answer(self, f_a, f_b):
        self.calls += 1
        return self.o


def test_duel_winner_becomes_champion(pop):
    theta = np.array([0.25, 0.25, 0.25, 0.25])
    user = SimulatedUser(theta, np.inf, np.random.default_rng(0))  # answers by utility, no noise
    result = rdps(POTHOLE, user, T=12, seed=1, population=pop)
    v = Evaluator(POTHOLE).features(TREES) @ theta
    assert len(result.champions) == 13
    for before, after in zip(result.champions, result.champions[1:]):
        assert after == before or v[after] > v[before]
    assert result.tree == TREES[result.index] and result.index == result.champions[-1]


def test_a_user_always_keeping_the_champion_keeps_it(pop):
    user = Always(1)
    result = rdps(POTHOLE, user, T=7, seed=2, population=pop)
    assert user.calls == 7 and len(set(result.champions)) == 1
    assert rdps(POTHOLE, Always(0.5), T=3, seed=2, population=pop).champions == result.champions[:4]


def test_challengers_are_uniform_and_never_the_champion(pop):
    result = rdps(POTHOLE, Always(0), T=400, seed=0, population=pop)  # challenger always wins
    steps = np.array(result.champions)
    assert np.all(steps[1:] != steps[:-1])
    counts = np.bincount(steps, minlength=len(TREES))
    assert counts.min() > 50  # ~80 each


def test_rdps_is_deterministic_and_refuses_bad_answers(pop):
    a = rdps(POTHOLE, Always(0), T=5, seed=3, population=pop)
    assert a.champions == rdps(POTHOLE, Always(0), T=5, seed=3, population=pop).champions
    with pytest.raises(ValueError, match="answer must be 1"):
        rdps(POTHOLE, Always(3), T=5, seed=3, population=pop)


def test_viper_baseline_is_the_best_return_viper_tree():
    kw = dict(max_depth=2, iterations=2, episodes=2)
    trees = viper_trees(POTHOLE, seed=0, **kw)
    tree = viper_baseline(POTHOLE, seed=0, n_episodes=10, **kw)
    assert tree in trees and all(depth(t) <= 2 for t in trees)
    assert tree == best_by_return(trees, POTHOLE, n_episodes=10, seed=10_000)


def test_viper_trees_are_one_viper_run_per_depth_on_its_own_stream():
    kw = dict(iterations=2, episodes=2)
    expected = []
    for depth_, rng in zip([1, 2, 3], seeding.viper_streams(5, 3)):
        expected += viper(POTHOLE, depth_, rng, **kw).trees
    assert viper_trees(POTHOLE, seed=5, max_depth=3, **kw) == list(dict.fromkeys(expected))


def test_viper_baseline_reproduces_the_committed_tree():
    """The shipped references' VIPER tree for (PotholeWorld, seed 0) comes out of the code again."""
    cache = json.loads((shipped("references") / "viper.json").read_text())
    tree = viper_baseline(POTHOLE, seed=0, **cache["settings"])
    assert tree == from_json(cache["entries"][f"{POTHOLE}/0"])
