"""Pairs a person can tell apart: what `PastelConfig.distinct` changes in the pairs and the scores.

`sessions`: PASTEL runs of the paper's length (40 PotholeWorld queries, 20 CartPole) answered by a
`SimulatedUser` (beta 10) for a few true preferences and seeds 0-2, default config, with
`distinct=False` (the pair choice before) and `distinct=True`. Per session we count asked pairs
that are indistinguishable (`distinct.indistinguishable`: actions differ on under 0.5 % of the
states a person would see, or all features within 0.01), repeated pairs (the same two
candidates again) and pairs repeated in behaviour (each tree acts alike with a tree of an earlier
pair), the distinct trees and behaviours shown, and the time `propose` takes per query.

`scores`: PASTEL's normalised score paired, `distinct=False` vs `True`, with
`experiments.run_job` on the committed references (regime beta10, the 35 theta x seeds 0-2 of
`ExperimentConfig`); rows go to a CSV (resumable) and the paired mean difference +- s.e. is printed.

    .venv/bin/python benchmarks/distinct_pairs.py sessions [--thetas 5 17 29] [--seeds 3]
    .venv/bin/python benchmarks/distinct_pairs.py scores [--jobs 2] [--out benchmarks/distinct_scores.csv]
        [--baseline pastel_lite/data/results/runs.csv]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core per process, as the latency figures state
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import csv
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from pastel_lite import experiments as ex
from pastel_lite.distinct import MIN_SHARE, Behaviour, indistinguishable, person_states, representatives
from pastel_lite.envs import ENV_IDS, env_info
from pastel_lite.pastel import PastelConfig, init_state, propose, step
from pastel_lite.population import load_population
from pastel_lite.users import SimulatedUser

SCORE_COLUMNS = ["env", "theta_index", "seed", "distinct", "score", "seconds"]


def session(env_id: str, theta_index: int, seed: int, distinct: bool) -> dict:
    """Run one session and return its counts (pairs, indistinguishable, repeats, trees shown, ms)."""
    theta = ex.true_preferences()[theta_index]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7, theta_index)))  # as run_job's
    user = SimulatedUser(theta, 10.0, rng)
    state = init_state(env_id, PastelConfig(distinct=distinct), seed)
    judge = Behaviour(person_states(state.dataset.obs), env_info(env_id).n_actions)  # the same for both arms
    pairs, propose_ms = [], []
    for _ in range(state.config.queries(env_id)):
        start = time.perf_counter()
        a, b = propose(state)
        propose_ms.append(1e3 * (time.perf_counter() - start))
        pairs.append((state.candidates[a], state.candidates[b], state.F[a], state.F[b], frozenset((a, b))))
        state = step(state, (a, b), user.answer(state.F[a], state.F[b]))
    bad = sum(indistinguishable(judge, ta, tb, fa, fb) for ta, tb, fa, fb, _ in pairs)
    repeated = len(pairs) - len({key for *_, key in pairs})
    alike_repeats = 0
    for n, (ta, tb, *_rest) in enumerate(pairs):
        for tc, td, *_ in pairs[:n]:
            D = judge.disagreement([ta, tb], [tc, td]) < MIN_SHARE
            if (D[0, 0] and D[1, 1]) or (D[0, 1] and D[1, 0]):
                alike_repeats += 1
                break
    shown = list(dict.fromkeys(t for ta, tb, *_ in pairs for t in (ta, tb)))
    behaviours = len(set(representatives(judge, shown).tolist()))
    return dict(
        env=env_id,
        theta_index=theta_index,
        seed=seed,
        distinct=distinct,
        pairs=len(pairs),
        indistinguishable=bad,
        repeated=repeated,
        alike_repeats=alike_repeats,
        trees=len(shown),
        behaviours=behaviours,
        propose_ms=float(np.mean(propose_ms)),
        propose_max_ms=float(np.max(propose_ms)),
    )


def sessions_table(envs: list[str], thetas: list[int], seeds: int) -> None:
    """Print one row per env and arm: sums over the sessions, and propose's mean / max ms."""
    print(f"{len(thetas)} theta {thetas} x seeds 0-{seeds - 1}, beta 10, default config")
    print(
        "| env | distinct | sessions | pairs | indistinguishable | repeated | repeated in behaviour "
        "| trees shown (mean) | behaviours shown (mean) | propose ms (mean) | propose ms (max) |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in envs:
        for distinct in (False, True):
            rows = [session(env_id, i, s, distinct) for i in thetas for s in range(seeds)]
            total = {
                k: sum(r[k] for r in rows)
                for k in ("pairs", "indistinguishable", "repeated", "alike_repeats")
            }
            mean = {k: np.mean([r[k] for r in rows]) for k in ("trees", "behaviours", "propose_ms")}
            print(
                f"| {env_id} | {distinct} | {len(rows)} | {total['pairs']} | "
                f"{total['indistinguishable']} | {total['repeated']} | {total['alike_repeats']} | "
                f"{mean['trees']:.1f} | "
                f"{mean['behaviours']:.1f} | {mean['propose_ms']:.1f} | "
                f"{max(r['propose_max_ms'] for r in rows):.1f} |",
                flush=True,
            )


def score_job(env_id: str, theta_index: int, seed: int, distinct: bool) -> dict:
    """Return the CSV row of one PASTEL run (beta10) with `distinct` on or off."""
    config = ex.ExperimentConfig()
    config = dataclasses.replace(config, pastel=dataclasses.replace(config.pastel, distinct=distinct))
    bounds = ex._load_json(ex.REFERENCES / f"{env_id}.json", config.settings())[str(theta_index)]
    row = ex.run_job(ex.Job(env_id, "PASTEL", "beta10", theta_index, seed), config, bounds)
    return dict(
        env=env_id,
        theta_index=theta_index,
        seed=seed,
        distinct=distinct,
        score=row["score"],
        seconds=row["seconds"],
    )


def paired(rows: list[dict], env_id: str) -> tuple[int, float, float, float, float]:
    """Return (pairs, mean False, mean True, mean difference True - False, its s.e.) for `env_id`."""
    by = {(r["theta_index"], r["seed"], r["distinct"]): float(r["score"]) for r in rows if r["env"] == env_id}
    keys = sorted({(i, s) for i, s, d in by if d} & {(i, s) for i, s, d in by if not d})
    off = np.array([by[(i, s, False)] for i, s in keys])
    on = np.array([by[(i, s, True)] for i, s in keys])
    diff = on - off
    se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
    return len(keys), float(off.mean()), float(on.mean()), float(diff.mean()), float(se)


def baseline_rows(path: Path) -> list[dict]:
    """Return the PASTEL beta10 rows of a results CSV (`pastel_lite/data/results/runs.csv`), as
    `distinct=False` rows."""
    return [
        dict(
            env=r["env"],
            theta_index=int(r["theta_index"]),
            seed=int(r["seed"]),
            distinct=False,
            score=r["score"],
            seconds=r["seconds"],
        )
        for r in ex.read_rows(path)
        if r["method"] == "PASTEL" and r["regime"] == "beta10"
    ]


def scores(envs: list[str], out: Path, jobs: int, baseline: Path | None) -> None:
    """Run the missing paired runs into `out` (appending) and print the paired comparison per env.

    With `baseline`, a results CSV written by this code with `distinct=False` (the default
    before the field), its PASTEL rows stand for the `distinct=False` runs not yet in `out`;
    the `distinct=False` runs that are in `out` are checked against it.
    """
    from joblib import Parallel, delayed

    def read() -> list[dict]:
        if not out.exists():
            return []
        with out.open(newline="") as fh:
            return [
                dict(
                    r,
                    theta_index=int(r["theta_index"]),
                    seed=int(r["seed"]),
                    distinct=r["distinct"] == "True",
                )
                for r in csv.DictReader(fh)
            ]

    config = ex.ExperimentConfig()
    known = baseline_rows(baseline) if baseline else []
    done = {(r["env"], r["theta_index"], r["seed"], r["distinct"]) for r in read() + known}
    todo = [
        (e, i, s, d)
        for e in envs
        for i in config.thetas()
        for s in config.seeds
        for d in (False, True)
        if (e, i, s, d) not in done
    ]
    for env_id in envs:
        load_population(env_id)
    new_file = not out.exists()
    start = time.perf_counter()
    with out.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=SCORE_COLUMNS)
        if new_file:
            writer.writeheader()
        calls = (delayed(score_job)(*job) for job in todo)
        for n, row in enumerate(Parallel(n_jobs=jobs, return_as="generator_unordered")(calls), start=1):
            writer.writerow(row)
            fh.flush()
            if n % 20 == 0:
                print(f"{n}/{len(todo)} runs, {time.perf_counter() - start:.0f} s", flush=True)
    rows = read()
    if known:
        ran = {(r["env"], r["theta_index"], r["seed"]): float(r["score"]) for r in rows if not r["distinct"]}
        same = [
            float(r["score"]) == ran[key]
            for r in known
            if (key := (r["env"], r["theta_index"], r["seed"])) in ran
        ]
        print(f"distinct=False rerun on this code: {sum(same)} of {len(same)} scores identical to {baseline}")
        ran_keys = set(ran)
        rows += [r for r in known if (r["env"], r["theta_index"], r["seed"]) not in ran_keys]
    print("| env | paired runs | distinct=False | distinct=True | True - False (mean +- s.e.) |")
    print("|---|---:|---:|---:|---:|")
    for env_id in envs:
        n, off, on, diff, se = paired(rows, env_id)
        print(f"| {env_id} | {n} | {off:.4f} | {on:.4f} | {diff:+.4f} +- {se:.4f} |")


def main() -> int:
    """Command line: `sessions` or `scores` (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "what",
        nargs="?",
        default="sessions",
        choices=["sessions", "scores"],
        help="sessions (default: what `make bench` runs) or the paired scores (long)",
    )
    ap.add_argument("--env", nargs="+", default=list(ENV_IDS))
    ap.add_argument(
        "--thetas", nargs="+", type=int, default=[5, 17, 29], help="indices into true_preferences()"
    )
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 of the sessions")
    ap.add_argument("--jobs", type=int, default=2, help="joblib workers of `scores`")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("distinct_scores.csv"))
    ap.add_argument("--baseline", type=Path, help="results CSV whose PASTEL rows stand for distinct=False")
    args = ap.parse_args()
    if args.what == "sessions":
        sessions_table(args.env, args.thetas, args.seeds)
    else:
        scores(args.env, args.out, args.jobs, args.baseline)
    return 0


if __name__ == "__main__":
    sys.exit(main())
