"""Rerun the committed rows of some methods, after a change to what they run, back in committed order.

A change to a default (the pair rule, say) changes every row of the methods that use it and no
other. This reruns exactly those rows of the shipped `runs.csv`, in three steps:

1. `DIR/runs.csv` is seeded with every committed row the selection leaves out (the rows the change
   cannot touch), with the committed `config.json` and a copy of the shipped references. A method
   the grid has but `runs.csv` lacks (one just added) keeps every committed row and runs its own.
2. `python -m pastel_lite.experiments all`, then `people`, run into `DIR` (`--jobs N`): a sweep
   skips the rows it finds, so only the selected rows run. A kill loses nothing; run it again.
3. `DIR/runs.csv` is rewritten in the committed rows' order (rows the committed file lacks go
   last), and the script prints, per env, method and regime, how many rerun rows differ from the
   committed ones in a column other than `seconds`.

Run it in a frozen clone of the change on a quiet machine (a row's `seconds` are its share of the
wall time). Then `--adopt DIR` writes DIR's rows over the shipped `runs.csv` (atomically), and
`python -m pastel_lite.report tables` / `readme` regenerate what is made from them; after a change
that moves trees, `strongest_bounds --offer-runs` and `person_scores --offer-runs` (README, "The
strongest known bounds").

Usage:
    .venv/bin/python scripts/rerun_methods.py --methods PASTEL,PASTEL-PFF --out DIR [--env ENV]
        [--regimes beta10,drift] [--jobs 2]
    .venv/bin/python scripts/rerun_methods.py --adopt DIR
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from pastel_lite.data_files import shipped
from pastel_lite.envs import ENV_IDS
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import METHODS, PEOPLE, REGIMES
from pastel_lite.runs import jobs_for
from pastel_lite.runs_file import COLUMNS, KEY_COLUMNS, read_rows, write_rows

RESULTS = shipped("results")
REFERENCES = shipped("references")


def key(row: dict) -> tuple[str, ...]:
    """The columns that identify a run, as strings."""
    return tuple(str(row[c]) for c in KEY_COLUMNS)


def selected(
    row: dict, methods: Sequence[str], envs: Sequence[str] | None, regimes: Sequence[str] | None
) -> bool:
    """Whether `row` is one of the rows to rerun: its method listed, its env and regime too if given."""
    return (
        row["method"] in methods
        and (not envs or row["env"] in envs)
        and (not regimes or row["regime"] in regimes)
    )


def kept_rows(
    committed: Sequence[dict],
    methods: Sequence[str],
    envs: Sequence[str] | None = None,
    regimes: Sequence[str] | None = None,
) -> list[dict]:
    """The committed rows the rerun keeps: every row `selected` leaves out, in committed order."""
    return [r for r in committed if not selected(r, methods, envs, regimes)]


def in_committed_order(committed: Sequence[dict], rows: Sequence[dict]) -> list[dict]:
    """`rows` ordered as the committed rows with the same key; rows the committed file lacks go last,
    in their own order. Raises `ValueError` if `rows` hold a key twice."""
    by_key = {}
    for r in rows:
        if key(r) in by_key:
            raise ValueError(f"the rerun's rows hold {'/'.join(key(r))} twice")
        by_key[key(r)] = r
    ordered = [by_key.pop(key(r)) for r in committed if key(r) in by_key]
    return ordered + list(by_key.values())


def changes(committed: Sequence[dict], rows: Sequence[dict]) -> dict[tuple[str, str, str], tuple[int, int]]:
    """Per (env, method, regime) of `rows`: (rows that differ from the committed row of the same key
    in a column other than `seconds`, or have none; rows)."""
    before = {key(r): r for r in committed}
    changed, total = Counter(), Counter()
    for r in rows:
        group = (r["env"], r["method"], r["regime"])
        total[group] += 1
        old = before.get(key(r))
        if old is None or any(str(old[c]) != str(r[c]) for c in COLUMNS if c != "seconds"):
            changed[group] += 1
    return {g: (changed[g], total[g]) for g in sorted(total)}


def grid_runs(methods: Sequence[str], envs: Sequence[str] | None, regimes: Sequence[str] | None) -> int:
    """How many runs of `experiments all` and `people` the selection holds (committed or not: a new
    method's rows are run for the first time)."""
    config = ExperimentConfig()
    jobs = [j for c in ("all", "people") for j in jobs_for(c, envs or ENV_IDS, config)]
    return sum(
        selected(dict(env=j.env_id, method=j.method, regime=j.regime), methods, envs, regimes) for j in jobs
    )


def rerun(methods: list[str], out: Path, envs: list[str] | None, regimes: list[str] | None, jobs: int) -> int:
    """Steps 1-3 of the module docstring; returns the number of rerun rows that changed."""
    committed = read_rows(RESULTS / "runs.csv")
    if not grid_runs(methods, envs, regimes):
        raise SystemExit(f"the grid runs no rows of methods {methods}, envs {envs}, regimes {regimes}")
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "runs.csv").exists():  # a second call resumes the sweep instead of reseeding
        write_rows(out / "runs.csv", kept_rows(committed, methods, envs, regimes))
        shutil.copy(RESULTS / "config.json", out / "config.json")
        shutil.copytree(REFERENCES, out / "references", dirs_exist_ok=True)
    for command in ("all", "people"):
        argv = [sys.executable, "-m", "pastel_lite.experiments", command, "--out", str(out)]
        argv += ["--references", str(out / "references"), "--jobs", str(jobs), "--no-progress"]
        for env in envs or []:
            argv += ["--env", env]
        subprocess.run(argv, check=True)
    rows = in_committed_order(committed, read_rows(out / "runs.csv"))
    write_rows(out / "runs.csv", rows)
    rerun_rows = [r for r in rows if selected(r, methods, envs, regimes)]
    moved = 0
    for (env, method, regime), (n_changed, n) in changes(committed, rerun_rows).items():
        print(f"{env} {method} {regime}: {n_changed} of {n} rows changed (columns other than seconds)")
        moved += n_changed
    return moved


def adopt(out: Path) -> None:
    """Write `out`'s rows, in committed order, over the shipped runs.csv."""
    committed = read_rows(RESULTS / "runs.csv")
    rows = in_committed_order(committed, read_rows(out / "runs.csv"))
    missing = {key(r) for r in committed} - {key(r) for r in rows}
    if missing:
        shown = ", ".join("/".join(k) for k in sorted(missing)[:5])
        raise SystemExit(
            f"{out / 'runs.csv'} lacks {len(missing)} committed rows ({shown}, ...): finish the rerun"
        )
    write_rows(RESULTS / "runs.csv", rows)
    print(f"{len(rows)} rows written to {RESULTS / 'runs.csv'}")


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: a rerun into `--out`, or `--adopt DIR`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", help=f"comma-separated, of {', '.join(METHODS)}")
    parser.add_argument("--env", action="append", choices=ENV_IDS, help="repeatable; default both envs")
    parser.add_argument(
        "--regimes", help=f"comma-separated, of {', '.join([*REGIMES, *PEOPLE])}; default all"
    )
    parser.add_argument("--out", type=Path, help="the rerun's results folder")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--adopt", type=Path, metavar="DIR", help="write DIR's rows over the shipped runs.csv"
    )
    args = parser.parse_args(argv)
    if args.adopt is not None:
        adopt(args.adopt)
        return 0
    if not args.methods or args.out is None:
        parser.error("a rerun needs --methods and --out (or pass --adopt DIR)")
    methods = args.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    regimes = args.regimes.split(",") if args.regimes else None
    unknown += [r for r in regimes or [] if r not in REGIMES and r not in PEOPLE]
    if unknown:
        parser.error(f"unknown method or regime: {', '.join(unknown)}")
    rerun(methods, args.out, args.env, regimes, args.jobs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
