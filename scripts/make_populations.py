"""Regenerate the shipped initial populations in pastel_lite/data/populations/ (one JSON + one NPZ per env).

Usage: .venv/bin/python scripts/make_populations.py [env_id ...]   (default: every env)
tests/test_population.py reruns each recorded configuration and checks the files match.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from pastel_lite.envs import ENV_IDS, MAX_DEPTH
from pastel_lite.population import initial_population, save_population

PARAMS = {"seed": 0, "iterations": 10, "episodes": 10, "n_random": 4, "max_states": 20_000}
"""The recorded configuration: `initial_population`'s defaults; `max_depth` is the env's cap."""


def main(env_ids: list[str]) -> None:
    """Generate, time and save the population of every env in `env_ids`."""
    for env_id in env_ids:
        params = {**PARAMS, "max_depth": MAX_DEPTH[env_id]}
        seed = params.pop("seed")
        start = time.perf_counter()
        population = initial_population(env_id, np.random.default_rng(seed), **params)
        seconds = time.perf_counter() - start
        save_population(population, {"seed": seed, **params})
        print(f"{env_id}: {len(population)} trees, {len(population.dataset)} states, {seconds:.1f} s")


if __name__ == "__main__":
    main(sys.argv[1:] or list(ENV_IDS))
