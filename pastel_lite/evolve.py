"""The evolutionary algorithm (paper §4.3): one EA per preference estimate, run a generation at a time.

`generation` runs one step of N EAs at once so that all their new trees are evaluated in a single
batched call; `evolve` is the visible loop over `generation` for one `theta`. The tree operators
(`crossover`, the mutations) are `tree_operators`' and are re-exported here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pastel_lite.dataset import Dataset
from pastel_lite.envs import MAX_DEPTH, env_info
from pastel_lite.oracles import preferred_actions
from pastel_lite.tree_operators import (
    MUTATIONS,
    crossover,
    mutate_fringe,
    mutate_random,
    mutate_rebuild,
    mutate_rebuild_group,
    mutate_remove,
)
from pastel_lite.trees import Tree, validate

if TYPE_CHECKING:
    from pastel_lite.evaluate import Evaluator

__all__ = [
    "MUTATIONS", "EAPopulation", "EvolveConfig", "crossover", "evolve", "generation", "init_populations",
    "mutate_fringe", "mutate_random", "mutate_rebuild", "mutate_rebuild_group", "mutate_remove",
]  # fmt: skip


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
    group_rebuild: float = 0.0
    """Relative weight (beside `mutation_weights`) of a subtree rebuild within one group of
    observation variables (`mutate_rebuild_group`); the default EA gives it 0.2 on CartPole
    (`pastel_config.MUTATION_WEIGHTS`, docs/DECISIONS.md, "Rebuilding within a group of variables")."""
    fringe: float = 0.0
    """Relative weight (beside the others) of fringe splits (`mutate_fringe`: leaves' rarest states go
    to another action); 0 in the default EA (measured, not adopted: docs/DECISIONS.md, "Fringe splits")."""
    theta_labels: float = 0.0
    """The share of the mutations that read the oracle's labels (rebuilds and removals) that read,
    instead, the best action for the EA's own theta (`oracles.preferred_actions`; PotholeWorld only);
    the default EA gives 0.5 on PotholeWorld (`pastel_config.THETA_LABELS`, docs/DECISIONS.md,
    "Rebuilding toward the estimate's lanes")."""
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
        if not self.group_rebuild >= 0:
            raise ValueError(f"group_rebuild must be a non-negative weight, got {self.group_rebuild}")
        if not self.fringe >= 0:
            raise ValueError(f"fringe must be a non-negative weight, got {self.fringe}")
        if not 0 <= self.theta_labels <= 1:
            raise ValueError(f"theta_labels is a share in [0, 1], got {self.theta_labels}")
        if self.max_depth is not None and self.max_depth < 1:
            raise ValueError(f"max_depth must be at least 1, got {self.max_depth}")

    def settings(self) -> dict:
        """`dataclasses.asdict`, without `group_rebuild`, `fringe` and `theta_labels` while they are 0:
        the cache keys, results configs and session-log headers written before the fields existed
        stay the same."""
        out = dataclasses.asdict(self)
        for late in ("group_rebuild", "fringe", "theta_labels"):
            if not out[late]:
                del out[late]
        return out

    @property
    def mutation_probabilities(self) -> np.ndarray:
        """The (5,) chances of each of `MUTATIONS`: `mutation_weights`, `group_rebuild` and `fringe`,
        normalised."""
        w = np.array([*self.mutation_weights, self.group_rebuild, self.fringe], dtype=float)
        return w / w.sum()

    @classmethod
    def quick(cls) -> EvolveConfig:
        """A small preset for tests, CI and the notebooks' quick mode."""
        return cls(population=8, elitism=2, generations=2)


EAPopulation = tuple[Tree, ...]

LABEL_READERS = (mutate_rebuild, mutate_remove, mutate_rebuild_group)
"""The mutations that read the oracle's labels (`dataset.actions`), which `EvolveConfig.theta_labels`
can point at the EA's own theta's best actions."""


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
    own: Dataset | None = None,
) -> list[Tree]:
    """`n` children of `parents`; a label-reading mutation reads `own` (the states labelled for this
    EA's theta) with probability `config.theta_labels`, else `dataset`."""

    def tournament() -> Tree:
        drawn = rng.integers(len(parents), size=config.tournament)
        return parents[drawn[np.argmax(fitness[drawn])]]

    p = config.mutation_probabilities
    children: list[Tree] = []
    while len(children) < n:
        a, b = tournament(), tournament()
        if rng.random() < config.p_crossover:
            a, b = crossover(a, b, rng, max_depth=cap)
        for child in (a, b):
            if rng.random() < config.p_mutation:
                mutate = MUTATIONS[rng.choice(len(MUTATIONS), p=p)]
                data = dataset
                if own is not None and mutate in LABEL_READERS and rng.random() < config.theta_labels:
                    data = own
                child = mutate(child, rng, dataset=data, max_depth=cap, env_id=env_id)
            children.append(child)
    return children[:n]


def _labelled(thetas: np.ndarray, dataset: Dataset, env_id: str) -> list[Dataset]:
    """One dataset per row of `thetas`: `dataset`'s states labelled and weighted for that theta."""
    actions, weights = preferred_actions(env_id, thetas, dataset.obs)
    return [Dataset(dataset.obs, a, w) for a, w in zip(actions, weights)]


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
    are evaluated in ONE `evaluator.features` call; known trees come from its cache. With
    `config.theta_labels`, that share of each EA's rebuilds and removals read `dataset`'s states
    labelled for its own theta.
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
    owns = _labelled(thetas, dataset, env_id) if config.theta_labels else [None] * len(thetas)
    elites, children = [], []
    for theta, pop, stream, own in zip(thetas, populations, rng.spawn(len(thetas)), owns):
        fitness = F[[row[t] for t in pop]] @ theta
        top = np.argsort(-fitness, kind="stable")[: config.elitism]
        elites.append(tuple(pop[i] for i in top))
        n_children = config.population - len(top)
        children.append(_offspring(pop, fitness, n_children, stream, env_id, dataset, config, cap, own))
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
