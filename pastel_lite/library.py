"""A library of trees grown offline for random preferences, which a run can add to its candidates.

The initial population Π0 holds VIPER's and CART's trees and a few random ones: trees grown for the
return, not for what a person may want. A run's EAs then have 20 (CartPole) or 40 (PotholeWorld)
queries' worth of generations to find the rest, guided by estimates that the first answers barely
constrain. The library is what EAs find, given more time, for preferences nobody holds:
`LibrarySettings.directions` directions drawn from a flat Dirichlet on the simplex, one EA each,
seeded from Π0 and run for `generations` generations. The `keep` best trees of each direction (by
that EA's own estimate of their features) join Π0's trees in the library. No person's answer goes
into it, and its directions are random draws, not the experiments' grid of true preferences (the
shipped file records them).

A run that uses it (`PastelConfig.uses_library`: by default on CartPole, not on PotholeWorld;
`library=True` is the PASTEL-LIB rows, `False` PASTEL-NOLIB) adds the shipped library of the run's
env to Π0 as its candidates; the EAs are seeded from both, by each estimate. docs/DECISIONS.md, "A
library of trees for random preferences", has the measurements.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from pastel_lite import seeding
from pastel_lite.data_files import shipped
from pastel_lite.envs import env_info
from pastel_lite.evaluate import Evaluator
from pastel_lite.evolve import generation, init_populations
from pastel_lite.pastel_config import PastelConfig
from pastel_lite.population import load_population
from pastel_lite.tree_formats import trees_from_json, trees_to_json
from pastel_lite.trees import Tree

__all__ = [
    "LIBRARY_DIR",
    "LibrarySettings",
    "build_library",
    "library_path",
    "library_settings",
    "load_library",
    "save_library",
]

LIBRARY_DIR = shipped("libraries")
"""The shipped libraries' folder (package data): one JSON of trees per env."""


@dataclass(frozen=True)
class LibrarySettings:
    """How a library is grown (recorded in its file; `build_library` with them remakes it)."""

    directions: int = 48
    """Random preference directions, one EA each."""
    generations: int = 60
    """Generations of each EA."""
    population: int = 32
    """Trees per EA (the env's default EA otherwise: its mutations, tournament, crossover)."""
    elitism: int = 4
    """Best trees each EA keeps unchanged."""
    keep: int = 2
    """Best trees of each direction that join the library."""

    def __post_init__(self) -> None:
        if min(self.directions, self.generations, self.keep) < 1 or not 1 <= self.elitism < self.population:
            raise ValueError(
                "need directions, generations and keep >= 1 and 1 <= elitism < population, got "
                f"{dataclasses.asdict(self)}"
            )


def build_library(env_id: str, settings: LibrarySettings | None = None) -> tuple[list[Tree], np.ndarray]:
    """Return the library of `env_id` grown with `settings` and the directions it was grown for.

    Π0's trees come first (the library never drops one), then each direction's `keep` best trees
    in direction order, each kept once. Deterministic: its streams are `seeding.library_stream`.
    """
    settings = settings or LibrarySettings()
    d = env_info(env_id).n_features
    rng = seeding.library_stream()
    directions = rng.dirichlet(np.ones(d), size=settings.directions)  # flat on the simplex
    pi0 = load_population(env_id)
    config = dataclasses.replace(
        PastelConfig().ea(env_id), population=settings.population, elitism=settings.elitism
    )
    evaluator = Evaluator(env_id, seed=seeding.LIBRARY_SEED)
    seeds = list(dict.fromkeys(pi0.trees))
    pops = init_populations(directions, seeds, evaluator.features(seeds), config.population)
    for _ in range(settings.generations):  # every EA in one batched evaluation per generation
        pops, _ = generation(directions, pops, evaluator, pi0.dataset, rng, config)
    pool = list(dict.fromkeys(t for pop in pops for t in pop))
    utilities = evaluator.features(pool) @ directions.T  # (pool, directions)
    chosen = [
        pool[i]
        for k in range(len(directions))
        for i in np.argsort(-utilities[:, k], kind="stable")[: settings.keep]
    ]
    return list(dict.fromkeys([*pi0.trees, *chosen])), directions


def library_path(env_id: str, folder: Path = LIBRARY_DIR) -> Path:
    """The library file of `env_id` in `folder`."""
    env_info(env_id)
    return Path(folder) / f"{env_id}.json"


def save_library(
    env_id: str,
    trees: list[Tree],
    directions: np.ndarray,
    settings: LibrarySettings,
    cpu_seconds: float,
    folder: Path = LIBRARY_DIR,
) -> Path:
    """Write a library (its trees, directions, settings and build time) to `folder`; return the path."""
    extra = dict(
        settings=dataclasses.asdict(settings),
        directions=np.round(directions, 6).tolist(),
        cpu_seconds=round(cpu_seconds, 1),
    )
    path = library_path(env_id, folder)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(trees_to_json(trees, env_id, extra=extra, indent=1) + "\n")
    return path


@cache
def load_library(env_id: str, folder: Path = LIBRARY_DIR) -> tuple[Tree, ...]:
    """Return the trees of `env_id`'s library in `folder` (default the shipped one; cached)."""
    path = library_path(env_id, folder)
    if not path.exists():
        raise ValueError(
            f"no library file {path}; pass the folder that holds it, or grow the shipped ones with "
            "`python scripts/make_libraries.py` in a checkout"
        )
    return tuple(trees_from_json(path.read_text(), env_id).trees)


def library_settings(env_id: str, folder: Path = LIBRARY_DIR) -> LibrarySettings:
    """Return the settings the library file of `env_id` in `folder` was grown with."""
    extra = trees_from_json(library_path(env_id, folder).read_text(), env_id).extra
    return LibrarySettings(**extra["settings"])
