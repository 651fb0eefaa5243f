"""Where the drifting person's loss comes from: the posterior after each answer, PASTEL against PASTEL-INFO.

Reruns the drifting person's runs (`PEOPLE["drift"]`: weights moving from θ `(i + 17) mod 35` to θ
`i`) with both pair rules, PASTEL (the direction of θ) and PASTEL-INFO (θ itself), and records after
every answer the posterior's effective number of particles, the cosine of its mean direction (the
512 heaviest particles, as the pair choice and the recommendation read them) to the θ the person
ends with and to the one they started from, and whether the answer agreed with the final θ. The
runs are `runs.run_job`'s: each PASTEL run's curve is checked against the committed row.

Usage: .venv/bin/python scripts/drift_posterior.py [--env CartPole-v1] [--seeds 3] [--jobs 2]
(CartPole, 3 seeds: 210 runs, about 8 minutes with 2 jobs).
"""

from __future__ import annotations

import argparse

import numpy as np
from joblib import Parallel, delayed

RULES = ("PASTEL", "PASTEL-INFO")


def diagnose(env_id: str, method: str, theta_index: int, seed: int) -> dict:
    """Run one drift job, recording the posterior after every answer; return its row and the records."""
    import pastel_lite.pastel as pastel
    from pastel_lite.experiment_config import ExperimentConfig
    from pastel_lite.experiment_grid import PEOPLE, true_preferences
    from pastel_lite.pastel_state import weights
    from pastel_lite.posterior import TOP, _top
    from pastel_lite.runs import Job, run_job

    preferences = true_preferences()
    end = preferences[theta_index]
    start = preferences[(theta_index + int(PEOPLE["drift"][1])) % len(preferences)]
    records: list[dict] = []
    step = pastel.step

    def cosine(a: np.ndarray, b: np.ndarray) -> float:
        return float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))

    def recorded(state, pair, o):  # the loop's own step, then a look at its posterior
        new = step(state, pair, o)
        w = weights(new)  # normalised
        thetas, top = _top(new.particles, w, TOP)  # the heaviest, as the pair choice reads them
        mean = top @ (thetas / thetas.sum(axis=1, keepdims=True))
        diff = state.F[pair[0]] - state.F[pair[1]]
        agrees = None if o is None else bool((diff @ end > 0) == (o > 0.5))
        records.append(
            dict(
                ess=1.0 / float(w @ w),
                cos_end=cosine(mean, end),
                cos_start=cosine(mean, start),
                agrees=agrees,
            )
        )
        return new

    pastel.step = recorded
    try:
        row = run_job(
            Job(env_id, method, "drift", theta_index, seed), ExperimentConfig(), dict(v_min=0.0, v_max=1.0)
        )
    finally:
        pastel.step = step
    return dict(row=row, records=records)


def main() -> None:
    """Run both rules on every θ and seed, check PASTEL's curves, and print the comparison."""
    from pastel_lite.data_files import shipped
    from pastel_lite.rescoring import rescored
    from pastel_lite.runs_file import read_rows
    from pastel_lite.strongest_bounds import load_strongest

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    keys = [(i, s) for s in range(args.seeds) for i in range(35)]
    out = Parallel(n_jobs=args.jobs)(delayed(diagnose)(args.env, m, i, s) for i, s in keys for m in RULES)
    runs = {(r["row"]["method"], r["row"]["theta_index"], r["row"]["seed"]): r for r in out}
    committed = {
        (int(r["theta_index"]), int(r["seed"])): r["curve_utility"]
        for r in read_rows(shipped("results") / "runs.csv")
        if r["env"] == args.env and r["method"] == "PASTEL" and r["regime"] == "drift"
    }
    same = sum(runs[("PASTEL", i, s)]["row"]["curve_utility"] == committed.get((i, s)) for i, s in keys)
    print(f"{len(runs)} runs; PASTEL's curves equal to the committed rows: {same} of {len(keys)}")
    strongest = load_strongest()  # the headline's bounds, as the report scores the rows
    rows = {m: rescored([runs[(m, i, s)]["row"] for i, s in keys], strongest) for m in RULES}
    score = {m: np.array([float(r["score"]) for r in rows[m]]) for m in RULES}
    series = {
        (m, k): np.array([[q[k] for q in runs[(m, i, s)]["records"]] for i, s in keys], dtype=float)
        for m in RULES
        for k in ("ess", "cos_end", "cos_start")
    }
    se = lambda x: float(x.std(ddof=1) / np.sqrt(len(x)))  # noqa: E731
    d = score["PASTEL"] - score["PASTEL-INFO"]
    print(f"final score, strongest bounds: PASTEL {score['PASTEL'].mean():.4f}, PASTEL-INFO "
          f"{score['PASTEL-INFO'].mean():.4f}, paired {d.mean():+.4f} ± {se(d):.4f}")  # fmt: skip
    T = series[("PASTEL", "ess")].shape[1]
    at = [q for q in (5, 10, 15, T) if q <= T]
    for m in RULES:
        agree = [
            q["agrees"]
            for i, s in keys
            for q in runs[(m, i, s)]["records"][T // 2 :]
            if q["agrees"] is not None
        ]
        print(f"{m}: after queries {at}: effective particles "
              f"{[round(float(series[(m, 'ess')][:, q - 1].mean())) for q in at]}, cosine to the final θ "
              f"{[round(float(series[(m, 'cos_end')][:, q - 1].mean()), 3) for q in at]}, to the first θ "
              f"{[round(float(series[(m, 'cos_start')][:, q - 1].mean()), 3) for q in at]}; "
              f"answers in the second half that agree with the final θ {np.mean(agree):.3f}")  # fmt: skip
    dc = series[("PASTEL", "cos_end")][:, -1] - series[("PASTEL-INFO", "cos_end")][:, -1]
    big = np.abs(d) > 0.05
    print(f"cosine to the final θ after the last query, paired: {dc.mean():+.4f} ± {se(dc):.4f}; "
          f"its correlation with the paired score: {np.corrcoef(d, dc)[0, 1]:.2f}")  # fmt: skip
    print(f"{big.sum()} runs move by more than 0.05 ({(d < -0.05).sum()} down, {(d > 0.05).sum()} up), "
          f"summing to {d[big].sum():+.3f} of the total {d.sum():+.3f}; the cosine to the final θ moved "
          f"{dc[d < -0.05].mean():+.3f} in those down, {dc[d > 0.05].mean():+.3f} in those up")  # fmt: skip


if __name__ == "__main__":
    main()
