"""The initial population Π0: VIPER trees, CART trees and random trees, with the oracle data.

A default population per env ships with the package, in `pastel_lite/data/populations/`
(`<env_id>.json` holds the trees and the seed and parameters that made them, `<env_id>.npz` the
dataset), so notebooks start in seconds; `scripts/make_populations.py` regenerates both.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from pastel_lite.data_files import shipped
from pastel_lite.dataset import Dataset, fit_tree
from pastel_lite.envs import env_info
from pastel_lite.tree_formats import trees_from_json, trees_to_json
from pastel_lite.trees import Leaf, Split, Tree, simplify, validate
from pastel_lite.viper import viper_depths

POPULATION_DIR = shipped("populations")
"""The shipped populations' folder (package data)."""
MIN_SIZE, MAX_SIZE = 30, 60


@dataclass(frozen=True, eq=False)
class Population:
    """Distinct, valid trees for `env_id` and the aggregated oracle data they were grown from."""

    env_id: str
    trees: tuple[Tree, ...]
    dataset: Dataset

    def __len__(self) -> int:
        return len(self.trees)

    def __repr__(self) -> str:
        return f"Population({self.env_id}, {len(self)} trees, {self.dataset!r})"


def random_tree(
    env_id: str,
    max_depth: int,
    low: np.ndarray,
    high: np.ndarray,
    rng: np.random.Generator,
    p_split: float = 0.7,
) -> Tree:
    """Return a random valid tree of depth <= `max_depth`: a root split, then splits w.p. `p_split`.

    Features are uniform, thresholds uniform in `[low[f], high[f]]` (`(obs_dim,)` arrays, e.g. the
    oracle data's range), leaves take uniform actions.
    """
    info = env_info(env_id)

    def grow(level: int) -> Tree:
        if level == max_depth or (level > 0 and rng.random() >= p_split):
            return Leaf(int(rng.integers(info.n_actions)))
        f = int(rng.integers(info.obs_dim))
        threshold = float(rng.uniform(low[f], high[f]))
        return Split(f, threshold, grow(level + 1), grow(level + 1))

    return validate(grow(0), env_id)


def initial_population(
    env_id: str,
    rng: np.random.Generator,
    max_depth: int | None = None,
    iterations: int = 10,
    episodes: int = 10,
    n_random: int = 4,
    max_states: int = 20_000,
) -> Population:
    """Return Π0 for `env_id`: 30–60 distinct simplified trees of depth <= `max_depth` (env cap).

    In order: the trees of one VIPER run per depth 1..max_depth (`iterations` x `episodes`), one
    weighted CART tree per depth fit to all VIPER data (subsampled to `max_states` rows), then
    random trees: `n_random`, or more until there are `MIN_SIZE`. Beyond `MAX_SIZE` distinct
    trees, VIPER trees are dropped at random (the CART and random trees stay). The dataset keeps
    every VIPER run's labelled states, subsampled to `max_states` rows.
    """
    info = env_info(env_id)
    cap = info.max_depth if max_depth is None else max_depth
    if not 1 <= cap <= info.max_depth:
        raise ValueError(f"max_depth must be in 1..{info.max_depth} for {env_id}, got {cap}")
    if not 0 <= n_random <= MAX_SIZE // 2:
        raise ValueError(
            f"n_random must be in 0..{MAX_SIZE // 2} (the population holds at most "
            f"{MAX_SIZE} trees), got {n_random}"
        )
    depths = range(1, cap + 1)
    runs = viper_depths(env_id, depths, rng, iterations=iterations, episodes=episodes)
    dataset = runs[0].dataset
    for run in runs[1:]:
        dataset = dataset.concat(run.dataset)
    dataset = dataset.subsample(max_states, rng)
    viper_trees = _distinct(t for run in runs for t in run.trees)
    cart_trees = [
        t
        for t in _distinct(fit_tree(dataset, d, int(rng.integers(2**31 - 1))) for d in depths)
        if t not in viper_trees
    ]
    room = MAX_SIZE - len(cart_trees) - n_random
    if len(viper_trees) > room:
        keep = np.sort(rng.choice(len(viper_trees), size=room, replace=False))
        viper_trees = [viper_trees[i] for i in keep]
    trees = viper_trees + cart_trees
    low, high = dataset.obs.min(axis=0), dataset.obs.max(axis=0)
    want = max(len(trees) + n_random, MIN_SIZE)
    while len(trees) < want:
        tree = simplify(random_tree(env_id, cap, low, high, rng))
        if tree not in trees:
            trees.append(tree)
    return Population(env_id, tuple(validate(t, env_id, cap) for t in trees), dataset)


def _distinct(trees: Iterable[Tree]) -> list[Tree]:
    return list(dict.fromkeys(simplify(t) for t in trees))


# --- shipped populations ---------------------------------------------------------------------


def population_paths(env_id: str, directory: Path = POPULATION_DIR) -> tuple[Path, Path]:
    """Return the `(json, npz)` paths of the population of `env_id` under `directory`."""
    env_info(env_id)
    return directory / f"{env_id}.json", directory / f"{env_id}.npz"


def save_population(population: Population, params: dict, directory: Path = POPULATION_DIR) -> None:
    """Write `population` as JSON (trees + `params`, e.g. the seed) and NPZ (dataset)."""
    json_path, npz_path = population_paths(population.env_id, directory)
    directory.mkdir(parents=True, exist_ok=True)
    json_path.write_text(trees_to_json(population.trees, population.env_id, extra=params, indent=1) + "\n")
    d = population.dataset
    np.savez_compressed(npz_path, obs=d.obs, actions=d.actions, weights=d.weights)


def shipped_params(env_id: str, directory: Path = POPULATION_DIR) -> dict:
    """Return the seed and `initial_population` arguments recorded with the shipped population."""
    return dict(trees_from_json(_read(population_paths(env_id, directory)[0])).extra)


@cache
def load_population(env_id: str, directory: Path = POPULATION_DIR) -> Population:
    """Return the shipped population of `env_id` (cached; its arrays are read-only)."""
    json_path, npz_path = population_paths(env_id, directory)
    bundle = trees_from_json(_read(json_path), env_id)
    with np.load(npz_path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in ("obs", "actions", "weights")}
    for a in arrays.values():
        a.flags.writeable = False
    return Population(env_id, tuple(bundle.trees), Dataset(**arrays))


def _read(path: Path) -> str:
    if not path.exists():
        raise ValueError(
            f"no population file {path}; pass the folder that holds it (`directory=`), or "
            "regenerate the shipped ones with `python scripts/make_populations.py` in a checkout"
        )
    return path.read_text()
