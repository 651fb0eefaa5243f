"""The paper's §5 experiments from the command line (docs/DESIGN.md, "Experiments and the metric").

`python -m pastel_lite.experiments {table2,table3,figure2,curves,all} [--quick] [--jobs N]` runs
three stages, each cached on disk: the VIPER baseline's tree per (env, seed), the reference
bounds `v_min`/`v_max` per (env, theta) in a references folder (`reference_caches`), and one CSV
row per run in `<out>/runs.csv` (`runs`, `runs_file`); then writes Markdown tables and plots
(`report`). The package ships the full reproduction's results (`RESULTS`) and references
(`REFERENCES`) and never writes there unless asked: without `--out` results go to
`./pastel-results[/quick]`, and without `--references` new reference entries to
`<user cache>/references[/quick]`; a cache entry missing there is taken from the shipped
references when it was computed with the same settings. `make reproduce` passes the shipped
folders explicitly, to update them in a checkout.

The parts, one concept each: the grid (`experiment_grid`), the budgets (`experiment_config`), the
metric (`metric`), the runs (`runs`), the results file (`runs_file`), the caches (`json_cache`,
`reference_caches`), parallelism (`parallel`) and the sweep (`sweep`). Their names are
re-exported here, so `experiments.normalized_score`, `experiments.read_rows` etc. keep working.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from pastel_lite.data_files import shipped, user_cache_dir
from pastel_lite.envs import ENV_IDS
from pastel_lite.experiment_config import REFERENCE_SEEDS, ExperimentConfig, ViperSettings
from pastel_lite.experiment_grid import (
    ABLATIONS,
    BASELINES,
    METHODS,
    PEOPLE,
    PEOPLE_LABELS,
    REGIME_LABELS,
    REGIMES,
    true_preferences,
)
from pastel_lite.json_cache import (
    REFERENCES,
    load_cache as _load_cache,  # noqa: F401  (the names before the split)
    load_json as _load_json,  # noqa: F401
    save_json as _save_json,  # noqa: F401
)
from pastel_lite.metric import (
    REFERENCE_SEED,
    SCORE_SEED,
    extreme_trees,
    normalize,
    normalized_score,
    reference_bounds,
    score_features,
)
from pastel_lite.parallel import as_finished, cluster, delayed_call, register_backend
from pastel_lite.reference_caches import ensure_references, ensure_viper
from pastel_lite.report import (
    KEY_COLUMNS,
    PAPER,
    markdown_tables,
    queries_to_reach,
    summarize,
    write_atomic,
    write_report,
)
from pastel_lite.runs import LOCKSTEP, Job, jobs_for, run_job
from pastel_lite.runs_file import (
    COLUMNS,
    LOCK_NAME,
    ResultsLocked,
    append_row,
    read_rows,
    repair_results,
    results_lock,
)
from pastel_lite.strongest_bounds import load_strongest
from pastel_lite.sweep import run_all

__all__ = [
    "ABLATIONS",
    "BASELINES",
    "COLUMNS",
    "DEFAULT_OUT",
    "KEY_COLUMNS",
    "LOCK_NAME",
    "METHODS",
    "PAPER",
    "REFERENCES",
    "REFERENCE_SEED",
    "REFERENCE_SEEDS",
    "PEOPLE",
    "PEOPLE_LABELS",
    "REGIMES",
    "REGIME_LABELS",
    "RESULTS",
    "SCORE_SEED",
    "ExperimentConfig",
    "Job",
    "ResultsLocked",
    "ViperSettings",
    "append_row",
    "as_finished",
    "cluster",
    "delayed_call",
    "ensure_references",
    "ensure_viper",
    "extreme_trees",
    "jobs_for",
    "main",
    "markdown_tables",
    "normalize",
    "normalized_score",
    "queries_to_reach",
    "read_rows",
    "reference_bounds",
    "repair_results",
    "results_lock",
    "run_all",
    "run_job",
    "score_features",
    "summarize",
    "true_preferences",
    "write_atomic",
    "write_report",
]

RESULTS = shipped("results")
"""The committed results of the full reproduction (package data: runs.csv, tables, figures)."""
DEFAULT_OUT = Path("pastel-results")
"""The CLI's results folder without `--out`, relative to the current folder (`quick/` inside for --quick)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run what `command` needs, then write tables and plots to the results folder."""
    parser = argparse.ArgumentParser(
        prog="python -m pastel_lite.experiments", description=__doc__.splitlines()[0]
    )
    parser.add_argument("command", choices=["table2", "table3", "figure2", "curves", "all", "people"])
    parser.add_argument("--quick", action="store_true", help="a few thetas, 1 seed, small budgets (minutes)")
    parser.add_argument("--jobs", type=_jobs_arg, default=1, help="parallel joblib workers (-1: all cores)")
    parser.add_argument(
        "--backend",
        type=_backend_arg,
        help="joblib backend (default loky): loky, threading, multiprocessing, sequential, "
        "dask or ray (a cluster: see --scheduler)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="the cluster of --backend dask (a scheduler, tcp://host:8786) or ray (a head, "
        "host:6379 or auto); without it a local one with --jobs workers",
    )
    parser.add_argument("--env", action="append", choices=ENV_IDS, help="repeatable; default both envs")
    parser.add_argument("--out", type=_folder_arg, help=f"results folder (default ./{DEFAULT_OUT}[/quick])")
    parser.add_argument(
        "--references",
        type=_folder_arg,
        help="reference cache (default <user cache>/references[/quick]; entries it lacks "
        "come from the shipped references)",
    )
    parser.add_argument(
        "--n-thetas",
        type=_count_arg(1, len(true_preferences())),
        help="use this many of the 35 true preferences (1..35)",
    )
    parser.add_argument("--seeds", type=_count_arg(1, 10_000), help="use seeds 0..N-1 (N >= 1)")
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bars (VIPER, references, runs)"
    )
    parser.add_argument(
        "--lockstep",
        type=_count_arg(1, 64),
        default=LOCKSTEP,
        help=f"CartPole runs played in lockstep per worker (default {LOCKSTEP}; 1: each alone; "
        "the results are the same)",
    )
    args = parser.parse_args(argv)
    if args.scheduler is not None and args.backend not in ("dask", "ray"):
        parser.error("--scheduler needs --backend dask or --backend ray")
    config = ExperimentConfig.quick() if args.quick else ExperimentConfig()
    if args.n_thetas is not None:
        config = dataclasses.replace(config, n_thetas=args.n_thetas)
    if args.seeds is not None:
        config = dataclasses.replace(config, seeds=tuple(range(args.seeds)))
    sub = "quick" if args.quick else ""
    out = args.out or DEFAULT_OUT / sub
    references = args.references or user_cache_dir() / "references" / sub
    envs = args.env or list(ENV_IDS)
    print(f"results: {out.resolve()}; reference cache: {references.resolve()}", flush=True)
    start = time.perf_counter()
    try:
        with results_lock(out), cluster(args.backend, args.scheduler, args.jobs) as where:
            if args.backend in ("dask", "ray"):
                print(f"running on {where}", flush=True)
            rows = run_all(
                args.command,
                envs,
                config,
                out,
                references,
                args.jobs,
                args.backend,
                not args.no_progress,
                args.lockstep,
            )
            strongest = {} if args.quick else load_strongest(references) or load_strongest()
            write_report(rows, out, config, strongest)  # under the lock: no second run starts meanwhile
    except (ResultsLocked, OSError) as e:  # another run holds `out`; a full disk (the row was not saved)
        parser.exit(1, f"{parser.prog}: error: {e}\n")
    print(f"{len(rows)} runs in {out / 'runs.csv'}; this command took {time.perf_counter() - start:.0f} s")
    return 0


def _jobs_arg(text: str) -> int:
    """argparse type of --jobs: a non-zero int."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if n == 0:
        raise argparse.ArgumentTypeError("0 workers would run nothing; use N >= 1, or -1 for all cores")
    return n


def _count_arg(lo: int, hi: int) -> Callable[[str], int]:
    """argparse type: an int in lo..hi."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"expected {lo}..{hi}, got {n}")
        return n

    return parse


def _backend_arg(name: str) -> str:
    """argparse type of --backend: a joblib backend this process knows (ray is registered on request)."""
    from joblib.parallel import BACKENDS, EXTERNAL_BACKENDS

    try:
        register_backend(name)
    except ImportError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    known = sorted({*BACKENDS, *EXTERNAL_BACKENDS, "ray"})
    if name not in known:
        raise argparse.ArgumentTypeError(f"unknown joblib backend {name!r}; use one of {', '.join(known)}")
    return name


def _folder_arg(text: str) -> Path:
    """argparse type of --out / --references: a folder path (it may not exist yet, but may not be a file)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder path, got an empty string")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file; pass a folder (it is created if missing)")
    return path


if __name__ == "__main__":
    sys.exit(main())
