"""Where a PASTEL run's learning curve loses: the recommendation against the best tree it already had.

Reruns PASTEL's β = 10 runs of one env and seed (the paper grid's θ; each run as `run_job` runs it,
so its curve equals the committed one) and, after every query, scores with the strongest known
bounds both the recommended tree and the best candidate the run had by then. The gap between the
two is what picking among the candidates costs; one minus the best candidate is what the EA has
not found yet.

Usage: .venv/bin/python scripts/early_queries.py [--env CartPole-v1] [--seed 0] [--jobs 2] [--out F.json]
Takes about 2 minutes for CartPole's 35 θ on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
from joblib import Parallel, delayed

from pastel_lite import _worker_cache, seeding
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import METHODS
from pastel_lite.experiments import true_preferences
from pastel_lite.metric import normalize, score_features
from pastel_lite.pastel import run_pastel
from pastel_lite.strongest_bounds import load_strongest
from pastel_lite.users import SimulatedUser


def per_query(env_id: str, theta_index: int, seed: int) -> tuple[list[float], list[float]]:
    """Return the (recommended, best candidate so far) scores after each query of one PASTEL run."""
    config = ExperimentConfig()
    theta = true_preferences()[theta_index]
    user = SimulatedUser(theta, 10.0, seeding.user_stream(seed, theta_index))
    pastel = dataclasses.replace(config.pastel, **METHODS["PASTEL"])
    evaluator = _worker_cache.run_evaluator(env_id, pastel.adaptive)
    result = run_pastel(env_id, user, pastel, seed, _worker_cache.population(env_id), evaluator)
    F = score_features(env_id, list(result.state.candidates), config.score_episodes)
    scores, _ = normalize(F @ theta, load_strongest()[env_id][str(theta_index)])
    recommended = [float(scores[r.recommendation]) for r in result.history]
    best = [float(scores[: r.n_candidates].max()) for r in result.history]  # candidates only grow
    return recommended, best


def main() -> None:
    """Print the mean recommended and best-candidate scores at a few queries."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", help="also write every run's two curves to this JSON file")
    args = parser.parse_args()
    thetas = range(len(true_preferences()))
    runs = Parallel(n_jobs=args.jobs)(delayed(per_query)(args.env, i, args.seed) for i in thetas)
    recommended, best = (np.array([run[j] for run in runs]) for j in (0, 1))
    for t in sorted({1, 2, 3, 5, 10, recommended.shape[1] // 2, recommended.shape[1]}):
        print(
            f"after {t:2d} queries: recommended {recommended[:, t - 1].mean():.3f}, "
            f"best candidate so far {best[:, t - 1].mean():.3f}"
        )
    if args.out:
        with open(args.out, "w") as handle:
            json.dump({"recommended": recommended.tolist(), "best": best.tolist()}, handle)


if __name__ == "__main__":
    main()
