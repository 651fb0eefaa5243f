"""EA operators keep trees valid and within the cap; rebuild is local; the EA is deterministic."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from sklearn.tree import DecisionTreeClassifier

from pastel_lite.envs import CARTPOLE, POTHOLE, env_info
from pastel_lite.evolve import (
    EvolveConfig,
    crossover,
    evolve,
    generation,
    init_populations,
    mutate_fringe,
    mutate_random,
    mutate_rebuild,
    mutate_rebuild_group,
    mutate_remove,
)
from pastel_lite.log_checks import config_from_dict
from pastel_lite.log_format import new_header
from pastel_lite.pastel import PastelConfig
from pastel_lite.tree_formats import from_sklearn
from pastel_lite.tree_operators import FRINGE_TAIL
from pastel_lite.trees import (
    Leaf,
    Split,
    act,
    depth,
    features_used,
    n_leaves,
    nodes,
    reaches,
    replace_at,
    validate,
)
from tests.strategies import random_trees


def oracle_data(env_id: str, n: int = 200, seed: int = 0) -> SimpleNamespace:
    """A Dataset-like object: random states, a fixed labelling rule, random weights."""
    rng = np.random.default_rng(seed)
    info = env_info(env_id)
    obs = rng.uniform(-1, 1, size=(n, info.obs_dim)) * (25 if env_id == POTHOLE else 1) + (
        25 if env_id == POTHOLE else 0
    )
    actions = (obs[:, 0] > obs[:, 0].mean()).astype(int) % info.n_actions
    return SimpleNamespace(obs=obs, actions=actions, weights=rng.uniform(0, 1, n))


DATA = {env: oracle_data(env) for env in (CARTPOLE, POTHOLE)}
ENV = st.sampled_from([CARTPOLE, POTHOLE])


@settings(max_examples=60, deadline=None)
@given(data=st.data(), env_id=ENV, cap=st.integers(1, 4), seed=st.integers(0, 2**16))
def test_operators_keep_trees_valid_and_within_the_cap(data, env_id, cap, seed):
    a, b = data.draw(random_trees(env_id, cap)), data.draw(random_trees(env_id, cap))
    rng = np.random.default_rng(seed)
    ds = DATA[env_id]
    outputs = [
        *crossover(a, b, rng, max_depth=cap),
        mutate_random(a, rng, dataset=ds, max_depth=cap, env_id=env_id),
        mutate_rebuild(a, rng, dataset=ds, max_depth=cap),
        mutate_remove(a, rng, dataset=ds),
    ]
    for out in outputs:
        validate(out, env_id, max_depth=cap)
    # crossover moves subtrees around; simplify can only merge leaves
    assert n_leaves(outputs[0]) + n_leaves(outputs[1]) <= n_leaves(a) + n_leaves(b)


def test_crossover_at_the_cap_picks_compatible_swap_points():
    deep = Split(0, 0.0, Split(1, 0.0, Split(2, 0.0, Leaf(0), Leaf(1)), Leaf(0)), Leaf(1))
    rng = np.random.default_rng(0)
    for _ in range(200):
        c1, c2 = crossover(deep, deep, rng, max_depth=3)
        assert depth(c1) <= 3 and depth(c2) <= 3


def test_mutate_random_draws_thresholds_inside_the_data_range():
    ds = DATA[POTHOLE]
    rng = np.random.default_rng(1)
    tree = Split(0, 25.0, Leaf(0), Leaf(2))
    for _ in range(100):
        out = mutate_random(tree, rng, dataset=ds, max_depth=2, env_id=POTHOLE)
        for _, node in nodes(out):
            if isinstance(node, Split) and node.threshold != 25.0:
                assert ds.obs[:, 0].min() <= node.threshold <= ds.obs[:, 0].max()
        assert out != tree


def _local_data():
    """PotholeWorld states: left of 25 the oracle switches at 10, right of 25 it switches at 40."""
    x = np.linspace(0.25, 49.75, 200)[:, None]
    actions = np.where(x[:, 0] <= 25, np.where(x[:, 0] < 10, 1, 0), np.where(x[:, 0] < 40, 2, 1))
    return SimpleNamespace(obs=x, actions=actions, weights=np.ones(200))


def _cart(obs, actions, weights, max_depth):
    clf = DecisionTreeClassifier(max_depth=max_depth, random_state=0)
    return from_sklearn(clf.fit(obs, actions, sample_weight=weights))


def test_rebuild_fits_only_the_states_reaching_the_node():
    ds = _local_data()
    tree = Split(0, 25.0, Leaf(0), Leaf(0))  # not simplified on purpose: three nodes to choose
    left = ds.obs[:, 0] <= 25
    expected = {
        (): _cart(ds.obs, ds.actions, ds.weights, 2),
        (0,): replace_at(tree, (0,), _cart(ds.obs[left], ds.actions[left], ds.weights[left], 1)),
        (1,): replace_at(tree, (1,), _cart(ds.obs[~left], ds.actions[~left], ds.weights[~left], 1)),
    }
    wrong = replace_at(tree, (0,), _cart(ds.obs, ds.actions, ds.weights, 1))
    assert wrong not in expected.values()
    seen = {mutate_rebuild(tree, np.random.default_rng(s), dataset=ds, max_depth=2) for s in range(40)}
    assert seen == set(expected.values())


def _cartpole_oracle(n: int = 400, seed: int = 1) -> SimpleNamespace:
    """CartPole-like states labelled by a rule that reads every variable (so CART wants them all)."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(n, 4))
    actions = (obs @ np.array([0.3, 0.5, 1.0, 0.8]) > 0).astype(int)
    return SimpleNamespace(obs=obs, actions=actions, weights=np.ones(n))


def test_rebuild_within_variables_splits_only_on_them():
    ds = _cartpole_oracle()
    free = {
        features_used(mutate_rebuild(Leaf(0), np.random.default_rng(s), dataset=ds, max_depth=4))
        for s in range(5)
    }
    assert any(len(used) > 2 for used in free)  # the plain refit reads the pole's variables too
    for variables in ((0, 1), (2, 3), (1,)):
        for s in range(5):
            tree = mutate_rebuild(
                Leaf(0), np.random.default_rng(s), dataset=ds, max_depth=4, variables=variables
            )
            assert features_used(tree) and features_used(tree) <= set(variables)


def test_group_rebuild_refits_within_one_cartpole_group_and_is_the_plain_refit_without_groups():
    ds = _cartpole_oracle()
    used = [
        features_used(
            mutate_rebuild_group(Leaf(0), np.random.default_rng(s), dataset=ds, max_depth=4, env_id=CARTPOLE)
        )
        for s in range(30)
    ]
    assert all(u <= {0, 1} or u <= {2, 3} for u in used)
    assert any(u <= {0, 1} for u in used) and any(u <= {2, 3} for u in used)  # both groups drawn
    pothole, tree = DATA[POTHOLE], Split(0, 25.0, Leaf(0), Leaf(1))
    for s in range(5):
        plain = mutate_rebuild(tree, np.random.default_rng(s), dataset=pothole, max_depth=3, env_id=POTHOLE)
        grouped = mutate_rebuild_group(
            tree, np.random.default_rng(s), dataset=pothole, max_depth=3, env_id=POTHOLE
        )
        assert grouped == plain


def test_group_rebuild_and_fringe_weights_zero_draw_the_mutations_as_before_the_fields():
    config = EvolveConfig()
    assert config.mutation_probabilities.tolist() == pytest.approx([0.4, 0.4, 0.2, 0.0, 0.0])
    grouped = EvolveConfig(mutation_weights=(0.4, 0.2, 0.2), group_rebuild=0.2)
    for before, now in ((config, config), (grouped, grouped)):
        a, b = np.random.default_rng(3), np.random.default_rng(3)
        w = np.array([*before.mutation_weights, before.group_rebuild])
        assert [a.choice(4, p=w / w.sum()) for _ in range(2000)] == [
            b.choice(5, p=now.mutation_probabilities) for _ in range(2000)
        ]
    assert not {"group_rebuild", "fringe"} & set(config.settings())  # older cache keys still match
    assert EvolveConfig(group_rebuild=0.2).settings()["group_rebuild"] == 0.2
    assert EvolveConfig(fringe=0.1).settings()["fringe"] == 0.1
    with pytest.raises(ValueError, match="group_rebuild"):
        EvolveConfig(group_rebuild=-1.0)
    with pytest.raises(ValueError, match="fringe"):
        EvolveConfig(fringe=-1.0)


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_fringe_splits_hand_at_most_the_tail_of_each_leafs_states_to_another_action(env_id):
    ds = _cartpole_oracle() if env_id == CARTPOLE else DATA[POTHOLE]
    groups = env_info(env_id).obs_groups or ((0,),)
    mid = float(np.median(ds.obs[:, 0]))
    parent = Split(0, mid, Leaf(0), Split(0, mid + (0.5 if env_id == CARTPOLE else 10.0), Leaf(1), Leaf(0)))
    leaves = [path for path, node in nodes(parent) if isinstance(node, Leaf)]
    at_leaf = {path: reaches(parent, path, ds.obs) for path in leaves}
    before = act(parent, ds.obs)
    groups_seen, moved, grown = set(), [], set()
    for s in range(60):
        child = mutate_fringe(parent, np.random.default_rng(s), dataset=ds, max_depth=4, env_id=env_id)
        validate(child, env_id, 4)
        changed = act(child, ds.obs) != before
        for path in leaves:  # each split leaf gives the other action to a tail of its states only
            assert changed[at_leaf[path]].sum() <= FRINGE_TAIL * at_leaf[path].sum() + 1
        was = dict(nodes(parent))
        new = {n.feature for p, n in nodes(child) if isinstance(n, Split) and isinstance(was.get(p), Leaf)}
        assert new and any(new <= set(g) for g in groups)  # at least one leaf split, all on one group
        groups_seen |= new
        grown.add(n_leaves(child) - n_leaves(parent))
        moved.append(changed.sum())
    if env_id == CARTPOLE:
        assert groups_seen & {0, 1} and groups_seen & {2, 3}  # both groups drawn
    assert grown == {1, 2, 3}  # one leaf always, each other with probability 1/2
    assert np.mean(np.array(moved) > 0) > 0.5  # the new leaves usually take some of the states


def test_fringe_split_of_a_tree_whose_leaves_sit_at_the_cap_is_the_tree():
    full = Split(2, 0.0, Leaf(0), Leaf(1))
    ds = _cartpole_oracle()
    assert mutate_fringe(full, np.random.default_rng(0), dataset=ds, max_depth=1, env_id=CARTPOLE) is full


def test_logs_record_group_rebuild_and_fringe_only_when_used_and_read_back_either_way():
    quick = PastelConfig.quick()
    header = json.loads(json.dumps(new_header(CARTPOLE, 0, quick)["config"]))  # as a log line holds it
    assert not {"group_rebuild", "fringe"} & set(header["evolve"])  # reads as a log from before them
    assert config_from_dict(PastelConfig, header) == quick
    for late in (EvolveConfig(group_rebuild=0.2), EvolveConfig(fringe=0.2)):
        config = PastelConfig(evolve=late)
        written = json.loads(json.dumps(new_header(CARTPOLE, 0, config)["config"]))
        assert config_from_dict(PastelConfig, written) == config


def test_rebuild_without_data_or_budget_gives_a_majority_leaf():
    ds = _local_data()
    ds.weights = np.where(ds.actions == 2, 10.0, 1.0)  # weighted majority (2) != count majority
    nowhere = Split(0, 100.0, Leaf(0), Leaf(1))  # no state reaches the right leaf
    outs = {mutate_rebuild(nowhere, np.random.default_rng(s), dataset=ds, max_depth=1) for s in range(30)}
    assert Split(0, 100.0, Leaf(2), Leaf(2)) not in outs  # the root was rebuilt (budget 1) ...
    assert Split(0, 100.0, Leaf(2), Leaf(1)) in outs  # left leaf: no budget -> majority leaf
    assert Split(0, 100.0, Leaf(0), Leaf(2)) in outs  # right leaf: no data -> majority of all


def test_remove_uses_the_weighted_majority_of_the_node_states():
    ds = _local_data()
    tree = Split(0, 25.0, Split(0, 10.0, Leaf(1), Leaf(0)), Leaf(2))
    outs = {mutate_remove(tree, np.random.default_rng(s), dataset=ds) for s in range(30)}
    heavy = SimpleNamespace(obs=ds.obs, actions=ds.actions, weights=np.where(ds.obs[:, 0] < 10, 9.0, 1.0))
    heavy_outs = {mutate_remove(tree, np.random.default_rng(s), dataset=heavy) for s in range(30)}
    # counts: left of 25 has more 0s (10..25) than 1s (<10); weights 9x on x<10 flip it to 1
    assert Split(0, 25.0, Leaf(0), Leaf(2)) in outs
    assert Split(0, 25.0, Leaf(1), Leaf(2)) in heavy_outs
    assert all(n_leaves(t) < n_leaves(tree) for t in outs | heavy_outs)


def test_operators_reject_bad_caps():
    ds = DATA[CARTPOLE]
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="max_depth must be at least 1"):
        crossover(Leaf(0), Leaf(1), rng, max_depth=0)
    with pytest.raises(ValueError, match="above max_depth=1"):
        mutate_rebuild(Split(0, 0.0, Split(1, 0.0, Leaf(0), Leaf(1)), Leaf(0)), rng, dataset=ds, max_depth=1)
    with pytest.raises(ValueError, match="max_depth must be at least 1"):
        EvolveConfig(max_depth=0)
    with pytest.raises(ValueError, match="elitism"):
        EvolveConfig(population=4, elitism=4)


# --- the EA, with a fake evaluator (no rollouts) ----------------------------------------------


class StructureEvaluator:
    """Features from structure alone: (share of leaves taking action 1, simplicity, depth/6, 0)."""

    def __init__(self, env_id=CARTPOLE):
        self.env_id, self.calls, self.seen = env_id, [], set()

    def features(self, trees):
        new = [t for t in dict.fromkeys(trees) if t not in self.seen]
        self.calls.append(len(new))
        self.seen.update(new)
        return np.array(
            [
                [np.mean([a == 1 for _, a in _leaves(t)]), 1 - (n_leaves(t) - 1) / 63, depth(t) / 6, 0.0]
                for t in trees
            ]
        ).reshape(len(trees), 4)


def _leaves(tree):
    return [(p, n.action) for p, n in nodes(tree) if isinstance(n, Leaf)]


SEEDS = [
    Split(2, 0.0, Leaf(0), Leaf(1)),
    Split(3, 0.1, Split(2, 0.0, Leaf(0), Leaf(1)), Leaf(1)),
    Split(0, 0.0, Leaf(0), Split(1, 0.2, Leaf(1), Leaf(0))),
]


def test_init_populations_takes_the_distinct_top_trees():
    F = StructureEvaluator().features(SEEDS + SEEDS[:1])
    pops = init_populations(np.array([[0, 1, 0, 0], [0, 0, 1, 0]]), SEEDS + SEEDS[:1], F, 2)
    assert pops[0] == (SEEDS[0], SEEDS[1]) and pops[1][0] in SEEDS[1:]
    with pytest.raises(ValueError, match="length 4"):
        init_populations(np.ones(3), SEEDS, F[:3], 2)
    with pytest.raises(ValueError, match="empty"):
        init_populations(np.ones(4), [], np.zeros((0, 4)), 2)


def test_generation_evaluates_all_new_trees_in_one_call_and_keeps_the_best():
    ev, config = StructureEvaluator(), EvolveConfig(population=8, elitism=2)
    thetas = np.random.default_rng(0).uniform(0, 1, (5, 4))
    pops = init_populations(thetas, SEEDS, ev.features(SEEDS), config.population)
    rng, best_fit = np.random.default_rng(3), np.full(5, -np.inf)
    for _ in range(4):
        n_calls = len(ev.calls)
        pops, best = generation(thetas, pops, ev, DATA[CARTPOLE], rng, config)
        assert [c > 0 for c in ev.calls[n_calls:]].count(True) <= 1  # one batched call with new trees
        assert all(len(p) == config.population for p in pops)
        fit = np.einsum("nd,nd->n", ev.features(best), thetas)
        assert (fit >= best_fit - 1e-12).all()
        best_fit = fit


def test_evolve_is_deterministic_and_finds_a_leaf_for_simplicity():
    def run(seed):
        return evolve(
            np.array([0, 1, 0, 0]),
            SEEDS,
            CARTPOLE,
            np.random.default_rng(seed),
            EvolveConfig(),
            StructureEvaluator(),
            DATA[CARTPOLE],
        )

    assert run(5) == run(5)
    assert isinstance(run(5), Leaf)


def test_evolve_rejects_bad_inputs():
    rng, ev, ds = np.random.default_rng(0), StructureEvaluator(), DATA[CARTPOLE]
    with pytest.raises(ValueError, match="length 4"):
        evolve(np.ones(3), SEEDS, CARTPOLE, rng, evaluator=ev, dataset=ds)
    with pytest.raises(ValueError, match="empty"):
        evolve(np.ones(4), [], CARTPOLE, rng, evaluator=ev, dataset=ds)
    with pytest.raises(ValueError, match="evaluator is for"):
        evolve(np.ones(4), [Leaf(0)], POTHOLE, rng, evaluator=ev, dataset=ds)


def test_evolve_in_potholeworld_keeps_the_best_seed_and_simplicity_gives_a_leaf():
    from pastel_lite.evaluate import Evaluator
    from pastel_lite.population import load_population

    pop, ev = load_population(POTHOLE), Evaluator(POTHOLE)
    best_seed = ev.features(pop.trees)[:, 0].max()
    config = EvolveConfig.quick()
    best = evolve(
        np.array([1, 0, 0, 0]), pop.trees, POTHOLE, np.random.default_rng(0), config, ev, pop.dataset
    )
    assert ev.features([best])[0, 0] >= best_seed
    leaf = evolve(
        np.array([0, 1, 0, 0]), pop.trees, POTHOLE, np.random.default_rng(0), config, ev, pop.dataset
    )
    assert isinstance(leaf, Leaf)
