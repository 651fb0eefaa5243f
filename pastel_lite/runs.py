"""The run grid of the paper's §5: one `Job` per (env, method, user noise, true preference, seed).

`jobs_for(command, envs, config)` lists the runs a table or figure needs; `run_job` runs one
(a PASTEL variant, RDPS or VIPER against a simulated user) and returns its `runs.csv` row: the
chosen tree's normalised score (`metric`) and the curve of scores after each query.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from pastel_lite import _worker_cache, seeding
from pastel_lite.baselines import rdps
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.estimates import cosine_to
from pastel_lite.evaluate import AdaptiveConfig
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import (
    ABLATIONS,
    BASELINES,
    METHODS,
    PEOPLE,
    REGIMES,
    own_scored,
    satisficer_thetas,
    true_preferences,
)
from pastel_lite.lockstep import Lockstep
from pastel_lite.metric import normalize, score_features
from pastel_lite.pastel import PastelConfig, User, run_pastel
from pastel_lite.person_scores import hidden_feature, own_score, satisficer
from pastel_lite.tree_formats import from_json, to_json
from pastel_lite.users import (
    DriftingUser,
    HiddenFeatureUser,
    LapseUser,
    SimulatedUser,
    SkipUser,
    TieUser,
    noise_beta,
)


@dataclass(frozen=True)
class Job:
    """One row of the results: a method on one env, user noise regime, true preference and seed."""

    env_id: str
    method: str
    regime: str
    theta_index: int
    seed: int

    @property
    def key(self) -> tuple[str, str, str, str, str]:
        """The CSV columns that identify this run (as strings)."""
        return (self.env_id, self.method, self.regime, str(self.theta_index), str(self.seed))


def user_beta(env_id: str, theta: np.ndarray, regime: str) -> float:
    """Return the Bradley–Terry beta of the simulated user of noise `regime` (`REGIMES`) for `theta`."""
    kind, value = REGIMES[regime]
    if kind == "beta":
        return value
    trees = _worker_cache.population(env_id).trees
    return noise_beta(theta, _worker_cache.run_evaluator(env_id, AdaptiveConfig()).features(trees), value)


def _person(job: Job, base: SimulatedUser, queries: int, episodes: int) -> User:
    """The simulated person `job.regime` (`PEOPLE`) around the Bradley–Terry user `base`."""
    kind, value = PEOPLE[job.regime]
    if kind == "hidden":
        return HiddenFeatureUser(base, lambda tree: float(hidden_feature([tree], job.env_id)[0]), value)
    if kind == "satisficer":
        return satisficer(job.env_id, base.theta, value, episodes)
    extra = seeding.person_stream(job.seed, job.theta_index)
    if kind == "lapse":
        return LapseUser(base, value, extra)
    if kind == "ties":
        return TieUser(base, value)
    if kind == "skip":
        return SkipUser(base, value, extra)
    start = true_preferences()[(job.theta_index + int(value)) % len(true_preferences())]
    return DriftingUser(start, base.theta, max(queries, 2), base.beta, base.rng)


def _theta_key(theta: np.ndarray) -> str:
    return ",".join(f"{x:g}" for x in theta)


def run_job(job: Job, config: ExperimentConfig, bounds: dict, viper_json: str | None = None) -> dict:
    """Run one job and return its CSV row (score of the chosen tree, curve of scores per query)."""
    start = time.perf_counter()
    theta = true_preferences()[job.theta_index]
    beta = 10.0 if job.regime in PEOPLE else user_beta(job.env_id, theta, job.regime)
    user = SimulatedUser(theta, beta, seeding.user_stream(job.seed, job.theta_index))
    if job.regime in PEOPLE:
        user = _person(job, user, config.pastel.queries(job.env_id), config.score_episodes)
    population, cosines = _worker_cache.population(job.env_id), []
    adaptive = config.pastel.adaptive
    if job.method == "VIPER":
        curve_trees = [from_json(viper_json)]
    elif job.method == "RDPS":
        result = rdps(
            job.env_id,
            user,
            config.pastel.queries(job.env_id),
            job.seed,
            population,
            _worker_cache.run_evaluator(job.env_id, adaptive),
        )
        curve_trees = [result.trees[i] for i in result.champions[1:]]
    else:
        pastel_config = dataclasses.replace(config.pastel, **METHODS[job.method])
        result = run_pastel(
            job.env_id,
            user,
            pastel_config,
            job.seed,
            population,
            _worker_cache.run_evaluator(job.env_id, adaptive),
        )
        curve_trees = [result.state.candidates[r.recommendation] for r in result.history] or [result.tree]
        cosines = [float(np.mean(cosine_to(r.estimates, theta))) for r in result.history]
    F = score_features(job.env_id, curve_trees, config.score_episodes)
    scores, raw = normalize(F @ theta, bounds)
    utilities = [float(f @ theta) for f in F]  # a dot product each: `F @ theta` may differ in the last bit
    if own_scored(job.regime):  # a person scored by its own utility among the known trees
        scores, raw, bounds, own = own_score(
            *PEOPLE[job.regime], job.env_id, theta, curve_trees, config.score_episodes
        )
        utilities = [float(u) for u in own]
    utility = utilities[-1]
    return dict(
        env=job.env_id,
        method=job.method,
        regime=job.regime,
        theta_index=job.theta_index,
        seed=job.seed,
        theta=_theta_key(theta),
        beta=round(beta, 6),
        score=float(scores[-1]),
        raw_score=float(raw[-1]),
        clipped=int(not 0.0 <= raw[-1] <= 1.0),
        utility=utility,
        v_min=bounds["v_min"],
        v_max=bounds["v_max"],
        **{f"f{j}": float(x) for j, x in enumerate(F[-1])},
        queries=0 if job.method == "VIPER" else len(curve_trees),
        seconds=round(time.perf_counter() - start, 3),
        curve=json.dumps([round(float(s), 5) for s in scores]),
        curve_utility=json.dumps(utilities),
        cosine=json.dumps([round(c, 5) for c in cosines]),
        tree=json.dumps(json.loads(to_json(curve_trees[-1], job.env_id)), separators=(",", ":")),
    )


LOCKSTEP = 12
"""CartPole runs per lockstep group in a sweep (`run_jobs`). With one EA generation per query a
run's rollouts are small batches, so merging more runs pays: 70 CartPole PASTEL runs in two fresh
sweep workers took 0.86x the worker time in groups of 12 as in groups of 4, and groups of 16 about
the same as 12 (docs/DECISIONS.md, "Runs in lockstep" and "Twelve runs in lockstep, frozen worker
caches, a contiguous gather").
PotholeWorld's runs go alone: its rollouts are a sixth of a run, and a lockstep of 4 did not pay."""


def lockstep_groups(jobs: Sequence[Job], size: int) -> list[list[Job]]:
    """Split `jobs`, in order, into groups of up to `size` consecutive CartPole jobs; other jobs alone."""
    if size < 1:
        raise ValueError(f"a lockstep group needs at least 1 run, got {size}")
    groups: list[list[Job]] = []
    for job in jobs:
        last = groups[-1] if groups else None
        if job.env_id == CARTPOLE and last and last[0].env_id == CARTPOLE and len(last) < size:
            last.append(job)
        else:
            groups.append([job])
    return groups


def run_jobs(
    jobs: Sequence[Job], config: ExperimentConfig, bounds: Sequence[dict], vipers: Sequence[str | None]
) -> list[dict]:
    """Run the jobs in lockstep, one thread each (`lockstep.Lockstep`), and return their rows in order.

    Each row is the one `run_job` returns alone but for `seconds`: the group's wall time split
    among its runs by each run's own thread time plus its rows' share of the merged rollouts, so
    the rows' seconds add up to the group's wall time. The first error of any run is raised once
    every run has ended.
    """
    if len(jobs) == 1:
        return [run_job(jobs[0], config, bounds[0], vipers[0])]
    lockstep = Lockstep(len(jobs))
    rows: list = [None] * len(jobs)
    errors: list[BaseException] = []
    cpu = [0.0] * len(jobs)

    def job(slot: int) -> dict:
        with _worker_cache.in_lockstep(lockstep, slot):
            return run_job(jobs[slot], config, bounds[slot], vipers[slot])

    def work(slot: int) -> None:
        start = time.thread_time()
        try:
            rows[slot] = lockstep.run(slot, lambda: job(slot))
        except BaseException as error:  # noqa: BLE001 (raised below, after every thread has ended)
            errors.append(error)
        finally:
            cpu[slot] = time.thread_time() - start

    start = time.perf_counter()
    threads = [threading.Thread(target=work, args=(i,), name=f"lockstep-{i}") for i in range(len(rows))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - start
    if errors:
        raise errors[0]
    own = [max(c - p + q, 0.0) for c, p, q in zip(cpu, lockstep.played, lockstep.charged)]
    total = sum(own)
    for row, mine in zip(rows, own):
        row["seconds"] = round(wall * (mine / total if total > 0 else 1 / len(rows)), 3)
    return rows


def run_group(
    owner_pid: int,
    jobs: Sequence[Job],
    config: ExperimentConfig,
    bounds: Sequence[dict],
    vipers: Sequence[str | None],
) -> list[dict]:
    """`run_jobs(jobs, ...)` as a sweep's worker runs it, then `_worker_cache.settle(owner_pid)`:
    the same rows, and the worker's caches frozen out of its later garbage collections."""
    rows = run_jobs(jobs, config, bounds, vipers)
    _worker_cache.settle(owner_pid)
    return rows


def _as_pastel(method: str, env_id: str, pastel: PastelConfig) -> bool:
    """Whether `method`, not PASTEL itself, runs exactly as PASTEL on `env_id` (the library variant
    whose choice is that env's default): its config equals PASTEL's once each resolves the library."""

    def resolved(config: PastelConfig) -> PastelConfig:
        return dataclasses.replace(config, library=config.uses_library(env_id))

    if method == "PASTEL" or method in BASELINES:  # the baselines' flags are empty: they are no config
        return False
    return resolved(dataclasses.replace(pastel, **METHODS[method])) == resolved(pastel)


def jobs_for(command: str, envs: Iterable[str], config: ExperimentConfig) -> list[Job]:
    """Return the runs `command` needs (table2, table3, figure2, curves or all)."""
    main = ("PASTEL", "RDPS", "VIPER")
    wanted: dict[str, list[tuple[str, str]]] = {
        "table2": [(m, "beta10") for m in main] + [(m, r) for r in ("eps0.05", "eps0.25") for m in main],
        "table3": [(m, "beta10") for m in ABLATIONS],
        "figure2": [(m, "beta10") for m in ("PASTEL", "VIPER")],
        "curves": [(m, "beta10") for m in ABLATIONS + main],
    }
    people = [(m, p) for p in PEOPLE for m in ("PASTEL", "PASTEL-EQ7", "RDPS", "VIPER")]
    people += [("PASTEL-FORGET", r) for r in ("beta10", "drift")]  # its gain under drift, its cost without
    people += [("PASTEL-INFO", r) for r in ("beta10", "eps0.25")]  # PotholeWorld only at eps = 0.25
    people += [("PASTEL-LIB", r) for r in ("beta10", "eps0.25")]  # where PASTEL starts from Π0 alone
    people += [("PASTEL-NOLIB", "beta10")]  # where PASTEL starts with the library
    if command not in (*wanted, "all", "people"):
        raise ValueError(f"unknown command {command!r}; use one of {', '.join([*wanted, 'all', 'people'])}")
    everything = itertools.chain(*wanted.values())  # `all` is the paper's experiments, without `people`
    pairs = list(
        dict.fromkeys(people if command == "people" else everything if command == "all" else wanted[command])
    )
    jobs = []
    satisficers = [i for i in config.thetas() if i in satisficer_thetas()]  # its 12 distinct people
    for env_id, (method, regime) in itertools.product(envs, pairs):
        if regime in REGIMES and regime != "beta10" and env_id != POTHOLE:
            continue  # the paper's noise regimes (Table 2) are PotholeWorld only
        if _as_pastel(method, env_id, config.pastel):
            continue  # e.g. PASTEL-LIB where the library is PASTEL's own default
        thetas = satisficers if regime == "satisficer" else config.thetas()
        jobs += [Job(env_id, method, regime, i, s) for i in thetas for s in config.seeds]
    return jobs
