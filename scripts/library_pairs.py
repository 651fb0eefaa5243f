"""What the library does to the questions a run asks: the asked pairs' utility gaps, PASTEL and PASTEL-LIB.

Reruns one env and regime's runs of both methods (`runs.run_job`, so each run's curve is checked
against the committed row) and records, for every answered pair, the gap `theta · (f_a - f_b)` on
the run's own features (the features the simulated user answers by) and whether the answer agreed
with theta. A noisy person answers a pair of close trees almost at random; this measures how close
the asked pairs are, and how many answers pointed the wrong way, in the first queries and in all.

It compares PASTEL with PASTEL-LIB, so it is for an env where PASTEL starts from Π0 alone
(PotholeWorld; `pastel_config.LIBRARY`): the grid has no CartPole PASTEL-LIB rows.

Usage: .venv/bin/python scripts/library_pairs.py [--env PotholeWorld-v0] [--regime eps0.25]
       [--seeds 3] [--jobs 2]   (PotholeWorld at eps = 0.25, 3 seeds: 210 runs; 9 min with --jobs 1)
"""

from __future__ import annotations

import argparse

import numpy as np
from joblib import Parallel, delayed

METHODS = ("PASTEL", "PASTEL-LIB")


def diagnose(env_id: str, method: str, regime: str, theta_index: int, seed: int) -> dict:
    """Run one job, recording every answered pair's gap under theta; return its row and the records."""
    import pastel_lite.pastel as pastel
    from pastel_lite.experiment_config import ExperimentConfig
    from pastel_lite.experiment_grid import true_preferences
    from pastel_lite.runs import Job, run_job

    theta = true_preferences()[theta_index]
    records: list[dict] = []
    step = pastel.step

    def recorded(state, pair, o):  # the loop's own step, after a look at the pair
        if o is not None and o != 0.5:
            gap = float((state.F[pair[0]] - state.F[pair[1]]) @ theta)
            records.append(dict(gap=abs(gap), agrees=(gap > 0) == (o > 0.5) if gap != 0 else None))
        return step(state, pair, o)

    pastel.step = recorded
    try:
        row = run_job(
            Job(env_id, method, regime, theta_index, seed), ExperimentConfig(), dict(v_min=0.0, v_max=1.0)
        )
    finally:
        pastel.step = step
    return dict(row=row, records=records)


def main() -> None:
    """Run both methods on every theta and seed, check the curves, and print the comparison."""
    from pastel_lite.data_files import shipped
    from pastel_lite.runs_file import read_rows

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="PotholeWorld-v0")
    parser.add_argument("--regime", default="eps0.25")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    from pastel_lite.pastel_config import PastelConfig

    if PastelConfig().uses_library(args.env):
        parser.error(f"PASTEL starts with the library on {args.env}, so it has no PASTEL-LIB rows to compare")
    keys = [(i, s) for s in range(args.seeds) for i in range(35)]
    calls = (delayed(diagnose)(args.env, m, args.regime, i, s) for i, s in keys for m in METHODS)
    out = Parallel(args.jobs)(calls)
    runs = {(r["row"]["method"], r["row"]["theta_index"], r["row"]["seed"]): r for r in out}
    committed = {
        (r["method"], int(r["theta_index"]), int(r["seed"])): r["curve_utility"]
        for r in read_rows(shipped("results") / "runs.csv")
        if r["env"] == args.env and r["regime"] == args.regime and r["method"] in METHODS
    }
    for m in METHODS:
        same = sum(runs[(m, i, s)]["row"]["curve_utility"] == committed.get((m, i, s)) for i, s in keys)
        print(f"{m}: curves equal to the committed rows: {same} of {len(keys)}")
    for first in (5, 10, None):
        label = f"first {first} answers" if first else "all answers"
        for m in METHODS:
            recs = [q for i, s in keys for q in runs[(m, i, s)]["records"][:first]]
            gaps = np.array([q["gap"] for q in recs])
            wrong = np.mean([q["agrees"] is False for q in recs])
            print(
                f"{label:>16}, {m:>10}: {len(recs)} answers, median gap {np.median(gaps):.4f}, "
                f"mean {gaps.mean():.4f}, share below 0.01 {np.mean(gaps < 0.01):.3f}, "
                f"answers against theta {wrong:.3f}"
            )


if __name__ == "__main__":
    main()
