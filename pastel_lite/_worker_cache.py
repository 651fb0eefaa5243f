"""Per-process caches of the experiments: each joblib worker loads Π0 and builds its evaluators once.

Private to `metric` and `runs`: an `Evaluator` caches every tree's features, so reusing one per
(env, purpose) across the jobs a worker runs saves the rollouts of trees it has already seen.
"""

from __future__ import annotations

from pastel_lite import seeding
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.population import Population, load_population

_CACHE: dict = {}


def population(env_id: str) -> Population:
    """Return the shipped Π0 of `env_id` (loaded once per process)."""
    return _CACHE.setdefault(("population", env_id), load_population(env_id))


def run_evaluator(env_id: str, adaptive: AdaptiveConfig | None) -> Evaluator:
    """Return the evaluator the runs on `env_id` share (the runs' adaptive evaluation)."""
    return _CACHE.setdefault(("run", env_id, adaptive), Evaluator(env_id, adaptive=adaptive))


def score_evaluator(env_id: str, episodes: int) -> Evaluator:
    """Return the fixed scoring evaluation: `episodes` episodes from seed `seeding.SCORE_SEED`."""
    key = ("score", env_id, episodes)
    if key not in _CACHE:
        _CACHE[key] = Evaluator(env_id, adaptive=None, seed=seeding.SCORE_SEED, n_episodes=episodes)
    return _CACHE[key]
