"""Benchmark: the same runs on an earlier commit and on this checkout, side by side, with their ratio.

Run: `.venv/bin/python benchmarks/speedup.py [--base COMMIT] [--rounds N]`. The base commit (default
`917a64c`, before the fit's early stop, the partitioned top particles and runs in lockstep) is
checked out in a temporary git worktree; each round runs a fixed sample of the paper's runs
(`SAMPLE`: PASTEL, PASTEL-PFF, PASTEL-EQ7 and PASTEL-CSS on three true preferences of each env,
seed 0) once in a fresh process of each checkout, alternating which goes first, so both see the
same machine. Each process runs the sample in order, as one sweep worker would (its caches warm up
the same way; a checkout with `runs.run_jobs` plays CartPole's runs in lockstep groups, as a sweep
does). Prints each side's seconds per env, the ratio, each round's ratio (their spread is the
machine's noise: `--base HEAD` measures it alone), and whether every row agrees in every column
but `seconds`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = [
    (env, method, theta, 0)
    for env in ("PotholeWorld-v0", "CartPole-v1")
    for method in ("PASTEL", "PASTEL-PFF", "PASTEL-EQ7", "PASTEL-CSS")
    for theta in (3, 17, 30)
]
WORKER = """
import json, sys
from pastel_lite.runs import Job, run_job
from pastel_lite.experiment_config import ExperimentConfig
config, bounds = ExperimentConfig(), dict(v_min=0.0, v_max=1.0)
jobs = [Job(env, method, "beta10", theta, seed) for env, method, theta, seed in json.loads(sys.argv[1])]
try:  # a checkout with runs in lockstep runs the sample as a sweep's worker would
    from pastel_lite.runs import LOCKSTEP, lockstep_groups, run_jobs
except ImportError:
    rows = [run_job(job, config, bounds) for job in jobs]
else:
    groups = lockstep_groups(jobs, LOCKSTEP)
    rows = [row for g in groups for row in run_jobs(g, config, [bounds] * len(g), [None] * len(g))]
for row in rows:
    print(json.dumps(row))
"""


def run_side(checkout: Path) -> list[dict]:
    """Run `SAMPLE` in a fresh process importing `pastel_lite` from `checkout`; return its rows."""
    out = subprocess.run(
        [sys.executable, "-c", WORKER, json.dumps(SAMPLE)],
        cwd=checkout,
        env={**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        check=True,
    )
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--base", default="917a64c")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        base = Path(scratch) / "base"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(base), args.base], check=True
        )
        try:
            seconds = {"base": {}, "this": {}}
            per_round = []  # (base s, this s) of each round: their spread is the machine's noise
            same = True
            for round_ in range(args.rounds):
                sides = [("base", base), ("this", ROOT)]
                rows = {name: run_side(path) for name, path in (sides if round_ % 2 == 0 else sides[::-1])}
                for name, side in rows.items():
                    for r in side:
                        seconds[name][r["env"]] = seconds[name].get(r["env"], 0.0) + r["seconds"]
                per_round.append(tuple(sum(r["seconds"] for r in rows[name]) for name in ("base", "this")))
                for a, b in zip(rows["base"], rows["this"]):
                    same &= {k: v for k, v in a.items() if k != "seconds"} == {
                        k: v for k, v in b.items() if k != "seconds"
                    }
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], check=True)
    print(f"{len(SAMPLE)} runs x {args.rounds} rounds per side (base {args.base} vs this checkout):")
    for env in seconds["base"]:
        b, t = seconds["base"][env], seconds["this"][env]
        print(f"  {env}: base {b:7.1f} s, this {t:7.1f} s, speed-up {b / t:.2f}x")
    b, t = sum(seconds["base"].values()), sum(seconds["this"].values())
    print(f"  both: base {b:7.1f} s, this {t:7.1f} s, speed-up {b / t:.2f}x")
    ratios = ", ".join(f"{rb / rt:.2f}x" for rb, rt in per_round)
    print(f"  each round, both envs: {ratios} (a gain smaller than their spread is the machine's noise)")
    print("  every row equal but seconds:", "yes" if same else "NO")


if __name__ == "__main__":
    main()
