"""Benchmark: seconds per PASTEL run (default config, fresh caches), where the time goes, and the
reproduction's wall time. Run: `.venv/bin/python benchmarks/pastel.py [--seeds N] [--against RULE]`;
`--against information` also runs every seed with that pair rule (`PastelConfig.selection`),
alternating with the default's, and prints the ratio of their mean seconds.

"posterior" is the particle posterior's pair choice and recommendation (`posterior.py`), "EA
operators" the generations' time outside rollouts, "other" the rest (estimate refits, Pareto fronts,
bookkeeping).

Targets (2-core machine): CartPole-v1 (T = 20) <= 10 s, PotholeWorld-v0 (T = 40) <= 5 s per run;
`python -m pastel_lite.experiments all --jobs 2` <= 20 min.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import time
from collections import defaultdict
from functools import wraps

import numpy as np

import pastel_lite.evaluate as evaluate
import pastel_lite.pastel as pastel
import pastel_lite.selection as selection
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.experiments import RESULTS
from pastel_lite.users import SimulatedUser

TARGET = {CARTPOLE: 10.0, POTHOLE: 5.0}
clock: dict[str, float] = defaultdict(float)
inside_generation = [False]


def timed(function, key):
    """Wrap `function` so its wall time adds to `clock[key]` (rollouts also split by caller)."""

    @wraps(function)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        if key == "generation":
            inside_generation[0] = True
        try:
            return function(*args, **kwargs)
        finally:
            spent = time.perf_counter() - start
            clock[key] += spent
            if key == "generation":
                inside_generation[0] = False
            elif key == "rollouts" and inside_generation[0]:
                clock["rollouts in generation"] += spent

    return wrapper


evaluate.rollout_trees_watched = timed(evaluate.rollout_trees_watched, "rollouts")
selection.answer_information = timed(selection.answer_information, "posterior")  # every pair rule
selection.direction_information = timed(selection.direction_information, "posterior")  # ... and the default
pastel.recommend_expected = timed(pastel.recommend_expected, "posterior")
pastel.generation = timed(pastel.generation, "generation")


def bench(env_id: str, seeds: int, against: str | None = None) -> None:
    """Print each seed's seconds and where they went, under the default pair rule and `against`."""
    theta = np.array([0.25, 0.25, 0.25, 0.25])
    default = pastel.PastelConfig()
    rules = [default.selection] + ([against] if against else [])
    times: dict[str, list[float]] = {rule: [] for rule in rules}
    for seed in range(seeds):
        for rule in rules if seed % 2 == 0 else rules[::-1]:  # each rule goes first as often
            clock.clear()
            user = SimulatedUser(theta, 10.0, np.random.default_rng(seed))
            config = dataclasses.replace(default, selection=rule)
            result = pastel.run_pastel(env_id, user, config, seed=seed)  # fresh Evaluator
            times[rule].append(result.seconds)
            total = result.seconds
            ea_ops = clock["generation"] - clock["rollouts in generation"]
            other = total - clock["rollouts"] - clock["posterior"] - ea_ops
            print(
                f"  seed {seed}, {rule:>11}: {total:5.2f} s | rollouts {clock['rollouts'] / total:4.0%}  "
                f"posterior {clock['posterior'] / total:4.0%}  EA operators {ea_ops / total:4.0%}  "
                f"other {other / total:4.0%} | {result.state.evaluator.stats()['episodes']} episodes"
            )
    mean = float(np.mean(times[default.selection]))
    verdict = "meets" if mean <= TARGET[env_id] else "MISSES"
    print(
        f"{env_id}: {mean:.2f} s per run (T = {default.queries(env_id)}), "
        f"{verdict} the {TARGET[env_id]:.0f} s target"
    )
    if against:
        print(f"  {default.selection} / {against}: {mean / float(np.mean(times[against])):.2f}x the seconds")


def reproduction_time() -> None:
    log = RESULTS / "reproduce.log"
    found = re.findall(r"this command took (\d+) s", log.read_text()) if log.exists() else []
    if found:
        print(
            f"reproduction (`experiments all --jobs 2`, from {log.name}): {int(found[-1]) / 60:.1f} min "
            f"(target 20 min)"
        )
    else:
        print(f"no finished reproduction log at {log}; run `make reproduce 2>&1 | tee {log}`")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--against", choices=selection.RULES, help="also time runs with this pair rule")
    args = parser.parse_args()
    for env_id in (POTHOLE, CARTPOLE):
        print(env_id)
        bench(env_id, args.seeds, args.against)
    reproduction_time()
