"""The evolutionary algorithm (paper §4.3): tree operators, one EA per preference estimate.

Operators take and return immutable trees and keep the depth cap; they share one signature,
`op(tree, rng, *, dataset, max_depth, env_id)` (`crossover` takes two trees). `generation` runs one step of
N EAs at once so that all their new trees are evaluated in a single batched call; `evolve` is the
visible loop over `generation` for one `theta`.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from pastel_lite.dataset import Dataset, fit_tree
from pastel_lite.envs import MAX_DEPTH, env_info
from pastel_lite.trees import (
    Leaf,
    Path,
    Split,
    Tree,
    depth,
    reaches,
    replace_at,
    simplify,
    subtree_at,
    validate,
)

if TYPE_CHECKING:
    from pastel_lite.evaluate import Evaluator


# --- operators -------------------------------------------------------------------------------


def _check_cap(max_depth: int, *trees: Tree) -> None:
    if max_depth < 1:
        raise ValueError(f"max_depth must be at least 1, got {max_depth}; use e.g. MAX_DEPTH[env_id]")
    for tree in trees:
        if _heights(tree)[0][2] > max_depth:
            raise ValueError(f"input tree has depth {depth(tree)}, above max_depth={max_depth}")


_OBS64: weakref.WeakKeyDictionary[Dataset, tuple[np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()


def _obs64(dataset: Dataset) -> np.ndarray:
    """Return `dataset.obs` as float64 in column-major order (made once per dataset), so that each
    feature column `reaches` tests is contiguous."""
    try:
        hit = _OBS64.get(dataset)
    except TypeError:  # a duck-typed dataset without weak references: no cache
        return np.asfortranarray(dataset.obs, dtype=float)
    if hit is None or hit[0] is not dataset.obs:
        hit = (dataset.obs, np.asfortranarray(dataset.obs, dtype=float))
        _OBS64[dataset] = hit
    return hit[1]


def _reaching(tree: Tree, path: Path, dataset: Dataset) -> np.ndarray:
    """`reaches(tree, path, dataset.obs)`, on the dataset's cached float64 copy."""
    return reaches(tree, path, _obs64(dataset))


@lru_cache(maxsize=1 << 12)
def _heights(tree: Tree) -> tuple[tuple[Path, Tree, int], ...]:
    """Return `(path, subtree, depth(subtree))` for every node in preorder, in one pass (remembered:
    tournaments draw the same parents again and again)."""
    out: list = []

    def visit(node: Tree, path: Path) -> int:
        i = len(out)
        out.append(None)
        h = (
            0
            if isinstance(node, Leaf)
            else 1 + max(visit(node.left, path + (0,)), visit(node.right, path + (1,)))
        )
        out[i] = (path, node, h)
        return h

    visit(tree, ())
    return tuple(out)


def _random_node(tree: Tree, rng: np.random.Generator) -> Path:
    paths = _heights(tree)
    return paths[rng.integers(len(paths))][0]


def _majority(actions: np.ndarray, weights: np.ndarray) -> int:
    """Return the weighted majority action (plain counts when all weights are zero)."""
    if weights.sum() <= 0:
        weights = np.ones(len(actions))
    return int(np.argmax(np.bincount(actions, weights=weights)))


def crossover(
    a: Tree,
    b: Tree,
    rng: np.random.Generator,
    *,
    max_depth: int,
    dataset: Dataset | None = None,
    env_id: str | None = None,
) -> tuple[Tree, Tree]:
    """Swap a random subtree of `a` with a random subtree of `b`; both children keep the cap.

    Takes the operators' keywords (`dataset`, `env_id` unused: a swap needs no data).

    The swap points are drawn uniformly among the pairs `(node of a, node of b)` for which both
    children stay within `max_depth` (swapping the roots always qualifies).
    """
    _check_cap(max_depth, a, b)
    na, nb = _heights(a), _heights(b)
    # level of each node and height of the subtree below it
    level_a, height_a = np.array([(len(p), h) for p, _, h in na], dtype=np.int64).T
    level_b, height_b = np.array([(len(p), h) for p, _, h in nb], dtype=np.int64).T
    ok = (level_a[:, None] + height_b[None, :] <= max_depth) & (
        level_b[None, :] + height_a[:, None] <= max_depth
    )
    pairs = np.flatnonzero(ok)  # the pairs in np.argwhere's (row-major) order
    i, k = divmod(int(pairs[rng.integers(len(pairs))]), ok.shape[1])
    (pa, sa, _), (pb, sb, _) = na[i], nb[k]
    return simplify(replace_at(a, pa, sb)), simplify(replace_at(b, pb, sa))


def mutate_random(
    tree: Tree, rng: np.random.Generator, *, dataset: Dataset, max_depth: int, env_id: str
) -> Tree:
    """Redraw a random node: a split gets a random feature and threshold, a leaf a new action.

    Thresholds are uniform over the feature's range in the oracle states reaching the node (all
    states if none does), so both sides stay reachable. A leaf above the depth cap becomes, with
    probability 1/2, a split of two leaves with different actions.
    """
    _check_cap(max_depth, tree)
    info = env_info(env_id)
    path = _random_node(tree, rng)
    node = subtree_at(tree, path)

    here = _reaching(tree, path, dataset)
    if not here.any():
        here = slice(None)

    def random_test() -> tuple[int, float]:
        feature = int(rng.integers(info.obs_dim))
        values = np.asarray(dataset.obs)[here, feature]
        return feature, float(rng.uniform(values.min(), values.max()))

    if isinstance(node, Split):
        new: Tree = Split(*random_test(), node.left, node.right)
    elif len(path) < max_depth and rng.random() < 0.5:
        left, right = rng.choice(info.n_actions, size=2, replace=False)
        new = Split(*random_test(), Leaf(int(left)), Leaf(int(right)))
    else:
        others = [a for a in range(info.n_actions) if a != node.action]
        new = Leaf(int(rng.choice(others)))
    return simplify(replace_at(tree, path, new))


def mutate_rebuild(
    tree: Tree,
    rng: np.random.Generator,
    *,
    dataset: Dataset,
    max_depth: int,
    env_id: str | None = None,
    oracle_actions: np.ndarray | None = None,
    max_states: int = 1000,
) -> Tree:
    """Refit the subtree at a random node by weighted CART on the oracle data reaching it.

    Labels are `oracle_actions` (default `dataset.actions`, already the oracle's). The fit gets
    the remaining depth budget `max_depth - level` and at most `max_states` of the reaching
    states, drawn uniformly (CART on all 20,000 aggregated states costs ~30 ms, on 1,000 ~1-2 ms).
    With no budget left it is the weighted majority leaf; with no data reaching the node, the
    majority leaf of all data.
    """
    _check_cap(max_depth, tree)
    labels = np.asarray(dataset.actions if oracle_actions is None else oracle_actions)
    weights = np.asarray(dataset.weights, dtype=float)
    path = _random_node(tree, rng)
    rows = np.flatnonzero(_reaching(tree, path, dataset))
    budget = max_depth - len(path)
    if len(rows) == 0:
        new: Tree = Leaf(_majority(labels, weights))
    elif budget == 0 or (labels[rows] == labels[rows[0]]).all():
        new = Leaf(_majority(labels[rows], weights[rows]))
    else:
        if len(rows) > max_states:
            rows = np.sort(rng.choice(rows, size=max_states, replace=False))
        local = Dataset(dataset.obs[rows], labels[rows], weights[rows])
        new = fit_tree(local, budget, random_state=int(rng.integers(2**31 - 1)))
    return simplify(replace_at(tree, path, new))


def mutate_remove(
    tree: Tree,
    rng: np.random.Generator,
    *,
    dataset: Dataset,
    max_depth: int | None = None,
    env_id: str | None = None,
) -> Tree:
    """Replace a random split's subtree by a leaf of its states' weighted majority oracle action.

    A leaf input is relabelled with the majority of all data. Without data reaching the chosen
    node, the majority of all data is used. `max_depth` and `env_id` are unused (a removal never
    deepens a tree); they are accepted so every mutation is called the same way.
    """
    splits = [path for path, node, _ in _heights(tree) if isinstance(node, Split)]
    path = splits[rng.integers(len(splits))] if splits else ()
    mask = _reaching(tree, path, dataset)
    if not mask.any():
        mask = np.ones(len(mask), dtype=bool)
    weights = np.asarray(dataset.weights, dtype=float)
    leaf = Leaf(_majority(np.asarray(dataset.actions)[mask], weights[mask]))
    return simplify(replace_at(tree, path, leaf))


MUTATIONS = (mutate_random, mutate_rebuild, mutate_remove)
"""The mutations, in the order of `EvolveConfig.mutation_weights`; each is called
`mutate(tree, rng, *, dataset=..., max_depth=..., env_id=...)`."""


# --- the EA ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class EvolveConfig:
    """Hyperparameters of one EA per estimate (defaults: docs/DESIGN.md, "The evolutionary algorithm")."""

    population: int = 16
    """K, trees per EA; seeded with the top-K candidates under theta."""
    elitism: int = 4
    """Best trees copied unchanged into the next generation (>= 1 keeps best fitness monotone)."""
    tournament: int = 3
    """Trees drawn per tournament; the fittest becomes a parent."""
    p_crossover: float = 0.6
    """Probability that two parents are recombined by subtree swap (else copied)."""
    p_mutation: float = 0.5
    """Probability that each child is mutated once."""
    mutation_weights: tuple[float, float, float] = (0.4, 0.4, 0.2)
    """Relative weights of random split / subtree rebuild / subtree removal."""
    generations: int = 5
    """G, generations per `evolve` call."""
    max_depth: int | None = None
    """Depth cap of every tree; None uses the env's cap (`MAX_DEPTH`)."""

    def __post_init__(self) -> None:
        if not 1 <= self.elitism < self.population:
            raise ValueError(
                f"need 1 <= elitism < population, got elitism={self.elitism}, population={self.population}"
            )
        if self.tournament < 1 or self.generations < 0:
            raise ValueError("tournament must be >= 1 and generations >= 0")
        if not (0 <= self.p_crossover <= 1 and 0 <= self.p_mutation <= 1):
            raise ValueError("p_crossover and p_mutation are probabilities in [0, 1]")
        w = np.asarray(self.mutation_weights, dtype=float)
        if w.shape != (3,) or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"mutation_weights must be 3 non-negative numbers, got {w}")
        if self.max_depth is not None and self.max_depth < 1:
            raise ValueError(f"max_depth must be at least 1, got {self.max_depth}")

    @classmethod
    def quick(cls) -> EvolveConfig:
        """A small preset for tests, CI and the notebooks' quick mode."""
        return cls(population=8, elitism=2, generations=2)


EAPopulation = tuple[Tree, ...]


def _check_thetas(thetas: np.ndarray, d: int) -> np.ndarray:
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    if thetas.ndim != 2 or thetas.shape[1] != d:
        raise ValueError(f"theta must have length {d} (one weight per feature), got shape {thetas.shape}")
    return thetas


def init_populations(
    thetas: np.ndarray, candidates: Sequence[Tree], F: np.ndarray, population: int
) -> list[EAPopulation]:
    """Return one population per row of `thetas` (N, d): the top distinct candidates under it.

    `F` (m, d) holds the candidates' features; each population has `min(population, distinct)`.
    """
    thetas = _check_thetas(thetas, np.shape(F)[-1])
    if len(candidates) == 0:
        raise ValueError("the seed population is empty; pass at least one tree")
    first = {tree: i for i, tree in reversed(list(enumerate(candidates)))}
    keep = np.array(sorted(first.values()))
    scores = thetas @ np.asarray(F, dtype=float)[keep].T  # (N, distinct)
    order = np.argsort(-scores, axis=1, kind="stable")[:, :population]
    return [tuple(candidates[keep[i]] for i in row) for row in order]


def _offspring(
    parents: EAPopulation,
    fitness: np.ndarray,
    n: int,
    rng: np.random.Generator,
    env_id: str,
    dataset: Dataset,
    config: EvolveConfig,
    cap: int,
) -> list[Tree]:
    def tournament() -> Tree:
        drawn = rng.integers(len(parents), size=config.tournament)
        return parents[drawn[np.argmax(fitness[drawn])]]

    weights = np.asarray(config.mutation_weights, dtype=float)
    children: list[Tree] = []
    while len(children) < n:
        a, b = tournament(), tournament()
        if rng.random() < config.p_crossover:
            a, b = crossover(a, b, rng, max_depth=cap)
        for child in (a, b):
            if rng.random() < config.p_mutation:
                mutate = MUTATIONS[rng.choice(len(MUTATIONS), p=weights / weights.sum())]
                child = mutate(child, rng, dataset=dataset, max_depth=cap, env_id=env_id)
            children.append(child)
    return children[:n]


def generation(
    thetas: np.ndarray,
    populations: Sequence[EAPopulation],
    evaluator: Evaluator,
    dataset: Dataset,
    rng: np.random.Generator,
    config: EvolveConfig | None = None,
) -> tuple[list[EAPopulation], list[Tree]]:
    """Run one generation of N EAs at once; return the new populations and each EA's best tree.

    `thetas` (N, d). Every EA draws from its own stream spawned from `rng`. All N EAs' children
    are evaluated in ONE `evaluator.features` call; known trees come from its cache.
    """
    config = config or EvolveConfig()
    thetas = _check_thetas(thetas, env_info(evaluator.env_id).n_features)
    if len(populations) != len(thetas) or any(len(p) == 0 for p in populations):
        raise ValueError(
            f"need one non-empty population per theta, got {len(populations)} populations "
            f"for {len(thetas)} thetas"
        )
    env_id = evaluator.env_id
    cap = config.max_depth or MAX_DEPTH[env_id]
    known = list(dict.fromkeys(t for pop in populations for t in pop))
    row = {tree: i for i, tree in enumerate(known)}
    F = evaluator.features(known)
    elites, children = [], []
    for theta, pop, stream in zip(thetas, populations, rng.spawn(len(thetas))):
        fitness = F[[row[t] for t in pop]] @ theta
        top = np.argsort(-fitness, kind="stable")[: config.elitism]
        elites.append(tuple(pop[i] for i in top))
        n_children = config.population - len(top)
        children.append(_offspring(pop, fitness, n_children, stream, env_id, dataset, config, cap))
    new = list(dict.fromkeys(t for kids in children for t in kids if t not in row))
    F_new = evaluator.features(new) if new else np.zeros((0, F.shape[1]))
    F_all = np.vstack([F, F_new])
    row.update({tree: len(known) + i for i, tree in enumerate(new)})
    populations = [e + tuple(c) for e, c in zip(elites, children)]
    best = [pop[int(np.argmax(F_all[[row[t] for t in pop]] @ th))] for pop, th in zip(populations, thetas)]
    return populations, best


def evolve(
    theta: np.ndarray,
    seed_trees: Sequence[Tree],
    env_id: str,
    rng: np.random.Generator,
    config: EvolveConfig | None = None,
    evaluator: Evaluator | None = None,
    dataset: Dataset | None = None,
) -> Tree:
    """Return the best tree under `theta` (d,) after `config.generations` generations.

    Defaults: a fresh adaptive `Evaluator(env_id)` and the shipped population's dataset.
    """
    config = config or EvolveConfig()
    theta = np.asarray(theta, dtype=float)
    d = env_info(env_id).n_features
    if theta.shape != (d,):
        raise ValueError(f"theta must have length {d} (one weight per feature), got shape {theta.shape}")
    if len(seed_trees) == 0:
        raise ValueError("the seed population is empty; pass at least one tree")
    cap = config.max_depth or MAX_DEPTH[env_id]
    for tree in seed_trees:
        validate(tree, env_id, cap)
    if evaluator is None:
        from pastel_lite.evaluate import Evaluator

        evaluator = Evaluator(env_id)
    if evaluator.env_id != env_id:
        raise ValueError(f"evaluator is for {evaluator.env_id}, not {env_id}")
    if dataset is None:
        from pastel_lite.population import load_population

        dataset = load_population(env_id).dataset
    populations = init_populations(theta, seed_trees, evaluator.features(seed_trees), config.population)
    best = [populations[0][0]]
    for _ in range(config.generations):
        populations, best = generation(theta[None], populations, evaluator, dataset, rng, config)
    return best[0]
