"""A sweep: every missing run of a command, VIPER trees and reference bounds first, under the results lock.

`run_all` is what `python -m pastel_lite.experiments` runs: it repairs `<out>/runs.csv`
(`runs_file`), fills the references folder (`reference_caches`), then runs the missing jobs in
parallel (`parallel`), appending each row as soon as its run finishes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.parallel import as_finished, delayed_call
from pastel_lite.reference_caches import ensure_references, ensure_viper
from pastel_lite.runs import LOCKSTEP, Job, jobs_for, lockstep_groups, run_group
from pastel_lite.runs_file import KEY_COLUMNS, append_row, read_rows, repair_results, results_lock


def run_all(
    command: str,
    envs: Sequence[str],
    config: ExperimentConfig,
    out: Path,
    references: Path,
    jobs: int | None = None,
    backend: Any = None,
    progress: bool = True,
    lockstep: int = LOCKSTEP,
) -> list[dict]:
    """Run every missing job of `command` (VIPER trees, references, runs) and return all CSV rows.

    Holds `results_lock(out)` throughout; repairs `out/runs.csv` first (`repair_results`), so a
    rerun after a kill keeps every finished row and runs only the rest. `jobs` and `backend` go to
    joblib (`as_finished`): None leaves them to an enclosing `joblib.parallel_config` (dask, ray
    and the like need a cluster: see `cluster`). Each row is appended as soon as its run finishes.
    """
    from tqdm.auto import tqdm

    if jobs is not None and (jobs == 0 or isinstance(jobs, bool) or not isinstance(jobs, int)):
        raise ValueError(f"jobs must be a non-zero int (N workers, -1 for all cores) or None, got {jobs!r}")
    wanted = jobs_for(command, envs, config)
    parallel = as_finished(jobs, backend)
    path = Path(out) / "runs.csv"
    with results_lock(out):
        done = {tuple(r[c] for c in KEY_COLUMNS) for r in repair_results(path)}
        todo = [j for j in wanted if j.key not in done]
        todo_envs = sorted({j.env_id for j in todo})
        viper = ensure_viper(todo_envs, config, references, parallel, progress)
        bounds = {
            e: ensure_references(
                e,
                {j.theta_index for j in todo if j.env_id == e},
                config,
                references,
                viper,
                parallel,
                progress,
            )
            for e in todo_envs
        }

        def call(group: list[Job]) -> Any:
            given = [bounds[j.env_id][str(j.theta_index)] for j in group]
            vipers = [viper[f"{j.env_id}/{j.seed}"] for j in group]
            return delayed_call(run_group, os.getpid(), group, config, given, vipers)

        calls = (call(group) for group in lockstep_groups(todo, lockstep))
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            with tqdm(total=len(todo), desc="runs", disable=not progress) as bar:
                for rows in parallel(calls):
                    for row in rows:
                        append_row(fd, row)
                    bar.update(len(rows))
        finally:
            os.close(fd)
    return read_rows(path)
