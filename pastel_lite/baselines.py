"""The paper's baselines (docs/DESIGN.md, "Ablations and baselines"): RDPS, a dueling champion, and VIPER.

RDPS asks the same user as PASTEL but only ever shows trees of the initial population Π0; VIPER
asks nobody: its answer is the VIPER tree with the best mean return, whatever the user wants.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from pastel_lite import seeding
from pastel_lite.envs import MAX_DEPTH, env_info
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.pastel import PAPER_QUERIES, User, ask
from pastel_lite.trees import Tree

if TYPE_CHECKING:
    from pastel_lite.population import Population

VIPER_SEED = seeding.VIPER_SEED
"""Base episode seed of the return comparison that picks the VIPER baseline's tree."""


@dataclass(frozen=True)
class RdpsResult:
    """RDPS's final champion, its run-time features, and the champion after every duel."""

    tree: Tree
    index: int
    features: np.ndarray
    """(d,) features of `tree` as the duels saw them."""
    champions: tuple[int, ...]
    """(T + 1,) Π0 indices: the initial champion, then the champion after each duel."""
    trees: tuple[Tree, ...]
    """Π0, the trees `champions` index into."""


def rdps(
    env_id: str,
    user: User,
    T: int | None = None,
    seed: int = 0,
    population: Population | None = None,
    evaluator: Evaluator | None = None,
    adaptive: AdaptiveConfig | None = AdaptiveConfig(),  # noqa: B008 (frozen, shared safely)
) -> RdpsResult:
    """Run T duels (default: the paper's budget): champion vs a uniformly random other tree of Π0.

    The champion starts uniformly at random; the duel's winner is the next champion ("about
    the same", 0.5, or a skipped duel keeps the champion). The user sees (champion, challenger)
    as `(f_a, f_b)`.
    """
    env_info(env_id)
    T = PAPER_QUERIES[env_id] if T is None else T
    if T < 0:
        raise ValueError(f"T must be >= 0 duels, got {T}")
    if population is None:
        from pastel_lite.population import load_population

        population = load_population(env_id)
    trees = tuple(dict.fromkeys(population.trees))
    if len(trees) < 2:
        raise ValueError(f"RDPS needs at least 2 distinct trees in Π0, got {len(trees)}")
    F = (evaluator or Evaluator(env_id, adaptive=adaptive)).features(trees)
    rng = seeding.stream(seed, seeding.RDPS)
    champions = [int(rng.integers(len(trees)))]
    for _ in range(T):
        champion = champions[-1]
        challenger = int(rng.integers(len(trees) - 1))
        challenger += challenger >= champion  # uniform over the trees other than the champion
        o = ask(user, F, trees, champion, challenger)  # a skip (None) keeps the champion too
        champions.append(challenger if o == 0 else champion)
    index = champions[-1]
    return RdpsResult(trees[index], index, F[index].copy(), tuple(champions), trees)


def viper_trees(
    env_id: str, seed: int = 0, max_depth: int | None = None, iterations: int = 10, episodes: int = 10
) -> list[Tree]:
    """Return the distinct trees of VIPER runs at depths 1..max_depth (default the env's cap).

    Depth `k` runs `viper(env_id, k, rng_k)` on its own stream (`seeding.viper_streams`); the runs
    go in lockstep (`viper_depths` with `rngs`), which gives the same trees.
    """
    from pastel_lite.viper import viper_depths

    max_depth = max_depth or MAX_DEPTH[env_id]
    depths = range(1, max_depth + 1)
    rngs = seeding.viper_streams(seed, max_depth)
    runs = viper_depths(env_id, depths, iterations=iterations, episodes=episodes, rngs=rngs)
    return list(dict.fromkeys(t for run in runs for t in run.trees))


def viper_baseline(
    env_id: str,
    seed: int = 0,
    max_depth: int | None = None,
    iterations: int = 10,
    episodes: int = 10,
    n_episodes: int = 100,
) -> Tree:
    """Return the VIPER tree (depths 1..max_depth) with the best mean return over `n_episodes`.

    Independent of any preference: compute it once per seed and score it under every theta.
    """
    from pastel_lite.viper import best_by_return

    trees = viper_trees(env_id, seed, max_depth, iterations, episodes)
    return best_by_return(trees, env_id, n_episodes=n_episodes, seed=seeding.VIPER_SEED + 1000 * seed)
