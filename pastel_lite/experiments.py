"""The paper's §5 experiments (docs/DESIGN.md, "Experiments and the metric"): preferences, score, runs, CLI.

`python -m pastel_lite.experiments {table2,table3,figure2,curves,all} [--quick] [--jobs N]` runs
three stages, each cached on disk: the VIPER baseline's tree per (env, seed), the reference
bounds `v_min`/`v_max` per (env, theta) in a references folder, and one CSV row per run in
`<out>/runs.csv`; then writes Markdown tables and plots with `pastel_lite.report` (whose names are
re-exported here, so `experiments.markdown_tables` etc. keep working).
The package ships the full reproduction's results (`RESULTS`) and references (`REFERENCES`) and
never writes there unless asked: without `--out` results go to `./pastel-results[/quick]`, and
without `--references` new reference entries to `<user cache>/references[/quick]`; a cache entry
missing there is taken from the shipped references when it was computed with the same settings.
`make reproduce` passes the shipped folders explicitly, to update them in a checkout.
Every method's chosen tree is scored with the same fixed evaluation (`score_episodes` episodes
from seed `SCORE_SEED`), never with the adaptive estimates a run saw, so methods compare fairly.

Nothing a sweep computed is lost to a kill: each row is appended whole (one write, then fsync)
after a header that is on disk before it; a rerun moves a torn or malformed line to
`runs.csv.damaged`, keeps every finished row and runs only the missing jobs. One run per results
folder at a time (an advisory lock on `<out>/.runs.lock`); the caches are replaced atomically and
an unreadable one is recomputed with a warning.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import itertools
import json
import math
import os
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pastel_lite import seeding
from pastel_lite.data_files import shipped, user_cache_dir
from pastel_lite.envs import ENV_IDS, POTHOLE
from pastel_lite.estimates import cosine_to
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.evolve import EvolveConfig, generation, init_populations
from pastel_lite.pastel import PastelConfig, run_pastel
from pastel_lite.report import (  # noqa: F401  (re-exported: notebooks and tests use ex.markdown_tables etc.)
    ABLATIONS,
    KEY_COLUMNS,
    PAPER,
    REGIME_LABELS,
    markdown_tables,
    queries_to_reach,
    summarize,
    write_atomic,
    write_report,
)
from pastel_lite.tree_formats import from_json, loads, to_json
from pastel_lite.trees import Tree
from pastel_lite.users import SimulatedUser, noise_beta

RESULTS = shipped("results")
"""The committed results of the full reproduction (package data: runs.csv, tables, figures)."""
REFERENCES = shipped("references")
"""The committed reference bounds and VIPER trees (package data), used for any entry a cache lacks."""
DEFAULT_OUT = Path("pastel-results")
"""The CLI's results folder without `--out`, relative to the current folder (`quick/` inside for --quick)."""
SCORE_SEED = seeding.SCORE_SEED
"""Base episode seed of the fixed scoring evaluation (disjoint from the runs' episodes 0..)."""
REFERENCE_SEED = seeding.REFERENCE_SEED
"""Base episode seed and stream seed of the reference EAs."""

_PAPER_ELICITATION = {"selection": "cosine", "recommendation": "vote"}
METHODS: dict[str, dict] = {
    "PASTEL": {},
    "PASTEL-DTEA": {"use_ea": False},
    "PASTEL-ITER": {"iterative": False},
    "PASTEL-PFF": {"pareto": False},
    "PASTEL-CSS": {"selection": "random"},
    "PASTEL-EQ7": _PAPER_ELICITATION,
    "PASTEL-EQ8": {"estimator": "sgd", "nonnegative": False, **_PAPER_ELICITATION},
    "RDPS": {},
    "VIPER": {},
}
"""Method -> its `PastelConfig` flags (docs/DESIGN.md, "Ablations and baselines"). Two rows undo our
defaults: PASTEL-EQ7 asks pairs by the paper's Eq. 7 and recommends by its vote (instead of the
particle posterior); PASTEL-EQ8 is the paper's elicitation as written, Eq. 7 and the vote on its
own estimates (one unconstrained Eq. 8 step per answer)."""

REGIMES: dict[str, tuple[str, float]] = {
    "beta10": ("beta", 10.0),
    "eps0.05": ("eps", 0.05),
    "eps0.25": ("eps", 0.25),
}
"""User noise: a fixed beta, or the beta at which Π0's best beats its worst w.p. 1 - eps."""


def true_preferences(d: int = 4, step: float = 0.25) -> np.ndarray:
    """Return every non-negative (d,) vector with entries in {0, step, .., 1} summing to 1: (35, 4).

    Rows in lexicographic order of their entries.
    """
    k = round(1 / step)
    if not np.isclose(k * step, 1.0) or d < 1:
        raise ValueError(f"step must divide 1 (e.g. 0.25) and d >= 1, got step={step}, d={d}")
    grid = [c for c in itertools.product(range(k + 1), repeat=d) if sum(c) == k]
    return np.array(grid, dtype=float) / k


@dataclass(frozen=True)
class ExperimentConfig:
    """Budgets of the reproduction; `quick()` is the minutes-long preset."""

    pastel: PastelConfig = field(default_factory=lambda: PastelConfig(distinct=False))
    """Config of every PASTEL variant (ablations replace its flags). `distinct=False`: the committed
    runs predate the distinct-pairs rule (docs/DECISIONS.md, "Pairs a person can tell apart")."""
    reference: EvolveConfig = field(
        default_factory=lambda: EvolveConfig(population=32, elitism=4, generations=30)
    )
    """The reference EA for v_max (theta) and v_min (-theta): a larger budget than a run's."""
    score_episodes: int = 100
    """Episodes of the fixed evaluation every chosen tree is scored with."""
    viper: dict = field(default_factory=lambda: dict(iterations=10, episodes=10))
    """VIPER baseline arguments (docs/DESIGN.md, "Trees: the initial population, oracles and VIPER")."""
    n_thetas: int | None = None
    """Use this many true preferences (evenly spaced through the 35), None for all."""
    seeds: tuple[int, ...] = (0, 1, 2)

    def __post_init__(self) -> None:
        n = self.n_thetas
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise ValueError(f"n_thetas must be None (all 35) or an int >= 1, got {n!r}")
        plain = all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds)
        if not self.seeds or not plain:
            raise ValueError(f"seeds must be a non-empty tuple of ints >= 0, got {self.seeds!r}")

    @classmethod
    def quick(cls) -> ExperimentConfig:
        """A few thetas, one seed, small EAs and evaluations."""
        return cls(
            pastel=PastelConfig.quick(),
            reference=EvolveConfig(population=8, elitism=2, generations=4),
            score_episodes=20,
            viper=dict(iterations=2, episodes=2, max_depth=3),
            n_thetas=3,
            seeds=(0,),
        )

    def thetas(self) -> list[int]:
        """Indices into `true_preferences()` this config runs."""
        n = len(true_preferences())
        k = n if self.n_thetas is None else min(self.n_thetas, n)
        return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))

    def settings(self) -> dict:
        """The fields the cached references depend on (JSON-able), with a fingerprint of each Π0."""
        settings = dict(
            reference=dataclasses.asdict(self.reference),
            score_episodes=self.score_episodes,
            reference_seeds=REFERENCE_SEEDS,
            populations=_population_fingerprints(),
        )
        return json.loads(json.dumps(settings))  # tuples -> lists, as they come back from the cache


REFERENCE_SEEDS = "pi0+viper+extremes|pi0+viper"
"""What the reference EAs start from, one EA pair per seeding (part of the cache key; see
`extreme_trees` and `reference_bounds`)."""


def _population_fingerprints() -> dict[str, str]:
    """Short SHA-256 of each shipped population's JSON, so a regenerated Π0 invalidates the cache."""
    import hashlib

    from pastel_lite.population import population_paths

    return {
        env_id: hashlib.sha256(population_paths(env_id)[0].read_bytes()).hexdigest()[:16]
        for env_id in ENV_IDS
    }


# --- per-process caches (each joblib worker builds its own) -----------------------------------

_CACHE: dict = {}


def _population(env_id: str):
    from pastel_lite.population import load_population

    return _CACHE.setdefault(("population", env_id), load_population(env_id))


def _run_evaluator(env_id: str, adaptive: AdaptiveConfig | None) -> Evaluator:
    return _CACHE.setdefault(("run", env_id, adaptive), Evaluator(env_id, adaptive=adaptive))


def score_features(env_id: str, trees: Sequence[Tree], episodes: int = 100) -> np.ndarray:
    """Return the (m, 4) features of `trees` under the fixed scoring evaluation (cached)."""
    key = ("score", env_id, episodes)
    if key not in _CACHE:
        _CACHE[key] = Evaluator(env_id, adaptive=None, seed=SCORE_SEED, n_episodes=episodes)
    return _CACHE[key].features(list(trees))


# --- stage 1 and 2: VIPER trees and reference bounds --------------------------------------------


def _viper_entry(env_id: str, seed: int, settings: dict) -> tuple[str, int, str]:
    from pastel_lite.baselines import viper_baseline

    return env_id, seed, to_json(viper_baseline(env_id, seed=seed, **settings), env_id)


def extreme_trees(env_id: str) -> list[Tree]:
    """Return the structural corner trees the reference EAs also start from.

    Every leaf, and for each observation variable the full tree at the depth cap that splits only
    on it (thresholds at quantiles of the oracle data, actions cycling through the action set,
    one tree per rotation). These sit at the extremes of the structural and explanation features
    (simplicity 0, one variable used) that an EA grown from Π0 rarely reaches in 30 generations,
    so `v_min` is the minimum it should be, not the value of a leaf.
    """
    from pastel_lite.envs import MAX_DEPTH, env_info
    from pastel_lite.trees import Leaf, Split

    info, data = env_info(env_id), _population(env_id).dataset
    n_leaves = 2 ** MAX_DEPTH[info.env_id]

    def full(feature: int, thresholds: np.ndarray, shift: int, lo: int, hi: int) -> Tree:
        if lo == hi:
            return Leaf((lo + shift) % info.n_actions)
        mid = (lo + hi) // 2
        return Split(
            feature,
            float(thresholds[mid]),
            full(feature, thresholds, shift, lo, mid),
            full(feature, thresholds, shift, mid + 1, hi),
        )

    trees: list[Tree] = [Leaf(a) for a in range(info.n_actions)]
    for f in range(info.obs_dim):
        thresholds = np.unique(np.quantile(data.obs[:, f], np.linspace(0.02, 0.98, n_leaves - 1)))
        if len(thresholds) == n_leaves - 1:  # distinct thresholds: no split is unreachable
            trees += [full(f, thresholds, shift, 0, n_leaves - 1) for shift in range(info.n_actions)]
    return trees


def _reference_entry(env_id: str, i: int, config: ExperimentConfig, known: list[Tree]) -> tuple[int, dict]:
    return i, reference_bounds(env_id, true_preferences()[i], config, known)


def reference_bounds(
    env_id: str, theta: np.ndarray, config: ExperimentConfig, known: Sequence[Tree] = ()
) -> dict:
    """Return `{"v_min", "v_max", ...}` for `theta` from reference EAs with `theta` and `-theta`.

    Two pairs of EAs (for `theta` and `-theta`): one starts from Π0, `known` (e.g. the VIPER
    trees) and `extreme_trees(env_id)`, the other from Π0 and `known` alone, because the corner
    trees can hold an EA in place (CartPole theta = (0.25, 0, 0.75, 0): v_max 0.771 with them,
    0.889 without). The bounds are the max and min of `theta @ f` (fixed scoring evaluation) over
    the seeds and all four EAs' final populations.
    """
    theta = np.asarray(theta, dtype=float)
    plain = list(dict.fromkeys(list(_population(env_id).trees) + list(known)))
    cornered = list(dict.fromkeys(plain + extreme_trees(env_id)))
    evaluator = Evaluator(env_id, seed=REFERENCE_SEED)
    pool = list(cornered)
    for pair, seeds in enumerate((cornered, plain)):
        for sign in (1.0, -1.0):
            rng = seeding.reference_stream(theta, sign, pair)
            pops = init_populations(
                sign * theta[None], seeds, evaluator.features(seeds), config.reference.population
            )
            for _ in range(config.reference.generations):
                pops, _best = generation(
                    sign * theta[None], pops, evaluator, _population(env_id).dataset, rng, config.reference
                )
            pool.extend(pops[0])
    pool = list(dict.fromkeys(pool))
    v = score_features(env_id, pool, config.score_episodes) @ theta
    hi, lo = int(np.argmax(v)), int(np.argmin(v))
    return dict(
        theta=theta.tolist(),
        v_max=float(v[hi]),
        v_min=float(v[lo]),
        tree_max=to_json(pool[hi], env_id),
        tree_min=to_json(pool[lo], env_id),
    )


def _theta_key(theta: np.ndarray) -> str:
    return ",".join(f"{x:g}" for x in theta)


def _load_json(path: Path, settings: dict) -> dict:
    """Return the cached entries in `path` if they were computed with `settings`, else `{}`.

    An empty, truncated or otherwise unreadable cache warns and returns `{}`: its entries are recomputed.
    """
    if not path.exists():
        return {}
    try:
        doc = loads(path.read_bytes())
        if not isinstance(doc, dict) or not isinstance(doc.get("entries"), dict):
            raise ValueError('expected an object with "settings" and "entries"')
    except (OSError, ValueError) as e:
        warnings.warn(f"{path}: the cache is unreadable ({e}); its entries will be recomputed", stacklevel=2)
        return {}
    return doc["entries"] if doc.get("settings") == settings else {}


def _load_cache(path: Path, settings: dict) -> dict:
    """Return `_load_json(path, settings)` over the shipped cache of the same name (read, never written).

    So a fresh cache folder (the user cache, a cluster's scratch folder) reuses every committed
    entry that was computed with `settings`, and computes only the rest.
    """
    fallback = REFERENCES / path.name
    same = fallback.resolve() == Path(path).resolve()
    return {**({} if same else _load_json(fallback, settings)), **_load_json(path, settings)}


def _save_json(path: Path, settings: dict, entries: dict) -> None:
    """Write the cache atomically: a kill leaves the old file or the new one, never a torn one."""
    write_atomic(path, json.dumps(dict(settings=settings, entries=entries), indent=1, sort_keys=True) + "\n")


def normalized_score(
    env_id: str,
    theta: np.ndarray,
    tree: Tree,
    config: ExperimentConfig | None = None,
    references: Path = REFERENCES,
) -> float:
    """Return `tree`'s score in [0, 1] under `theta` (d,): `(v - v_min) / (v_max - v_min)`, clipped.

    Bounds come from the cache in `references` (else the shipped one) when `theta` is one of
    `true_preferences()` and the cache matches `config`; otherwise the reference EAs run now
    (without the VIPER trees among their seeds). Nothing is written.
    """
    config = config or ExperimentConfig()
    theta = np.asarray(theta, dtype=float)
    matches = np.flatnonzero(np.all(np.isclose(true_preferences(), theta), axis=1))
    entries = _load_cache(Path(references) / f"{env_id}.json", config.settings())
    if matches.size and str(int(matches[0])) in entries:
        bounds = entries[str(int(matches[0]))]
    else:
        bounds = reference_bounds(env_id, theta, config)
    return float(_score(score_features(env_id, [tree], config.score_episodes) @ theta, bounds)[0][0])


# --- stage 3: one run --------------------------------------------------------------------------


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


def _user_beta(env_id: str, theta: np.ndarray, regime: str) -> float:
    kind, value = REGIMES[regime]
    if kind == "beta":
        return value
    return noise_beta(
        theta, _run_evaluator(env_id, AdaptiveConfig()).features(_population(env_id).trees), value
    )


def _score(v: np.ndarray, bounds: dict) -> tuple[np.ndarray, np.ndarray]:
    raw = (v - bounds["v_min"]) / max(bounds["v_max"] - bounds["v_min"], 1e-12)
    return np.clip(raw, 0.0, 1.0), raw


def run_job(job: Job, config: ExperimentConfig, bounds: dict, viper_json: str | None = None) -> dict:
    """Run one job and return its CSV row (score of the chosen tree, curve of scores per query)."""
    start = time.perf_counter()
    theta = true_preferences()[job.theta_index]
    beta = _user_beta(job.env_id, theta, job.regime)
    user = SimulatedUser(theta, beta, seeding.user_stream(job.seed, job.theta_index))
    population, cosines = _population(job.env_id), []
    adaptive = config.pastel.adaptive
    if job.method == "VIPER":
        curve_trees = [from_json(viper_json)]
    elif job.method == "RDPS":
        from pastel_lite.baselines import rdps

        result = rdps(
            job.env_id,
            user,
            config.pastel.queries(job.env_id),
            job.seed,
            population,
            _run_evaluator(job.env_id, adaptive),
        )
        curve_trees = [result.trees[i] for i in result.champions[1:]]
    else:
        pastel_config = dataclasses.replace(config.pastel, **METHODS[job.method])
        result = run_pastel(
            job.env_id, user, pastel_config, job.seed, population, _run_evaluator(job.env_id, adaptive)
        )
        curve_trees = [result.state.candidates[r.recommendation] for r in result.history] or [result.tree]
        cosines = [float(np.mean(cosine_to(r.estimates, theta))) for r in result.history]
    F = score_features(job.env_id, curve_trees, config.score_episodes)
    scores, raw = _score(F @ theta, bounds)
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
        utility=float(F[-1] @ theta),
        v_min=bounds["v_min"],
        v_max=bounds["v_max"],
        **{f"f{j}": float(x) for j, x in enumerate(F[-1])},
        queries=0 if job.method == "VIPER" else len(curve_trees),
        seconds=round(time.perf_counter() - start, 3),
        curve=json.dumps([round(float(s), 5) for s in scores]),
        cosine=json.dumps([round(c, 5) for c in cosines]),
        tree=json.dumps(json.loads(to_json(curve_trees[-1], job.env_id)), separators=(",", ":")),
    )


COLUMNS = [
    "env",
    "method",
    "regime",
    "theta_index",
    "seed",
    "theta",
    "beta",
    "score",
    "raw_score",
    "clipped",
    "utility",
    "v_min",
    "v_max",
    "f0",
    "f1",
    "f2",
    "f3",
    "queries",
    "seconds",
    "curve",
    "cosine",
    "tree",
]
"""The results CSV's columns; f0..f3 are the chosen tree's scoring features (`FEATURE_NAMES[env]`)."""


def jobs_for(command: str, envs: Iterable[str], config: ExperimentConfig) -> list[Job]:
    """Return the runs `command` needs (table2, table3, figure2, curves or all)."""
    main = ("PASTEL", "RDPS", "VIPER")
    wanted: dict[str, list[tuple[str, str]]] = {
        "table2": [(m, "beta10") for m in main] + [(m, r) for r in ("eps0.05", "eps0.25") for m in main],
        "table3": [(m, "beta10") for m in ABLATIONS],
        "figure2": [(m, "beta10") for m in ("PASTEL", "VIPER")],
        "curves": [(m, "beta10") for m in ABLATIONS + main],
    }
    if command not in (*wanted, "all"):
        raise ValueError(f"unknown command {command!r}; use one of {', '.join([*wanted, 'all'])}")
    pairs = list(dict.fromkeys(itertools.chain(*wanted.values()) if command == "all" else wanted[command]))
    jobs = []
    for env_id, (method, regime) in itertools.product(envs, pairs):
        if regime != "beta10" and env_id != POTHOLE:
            continue  # the paper's noise regimes (Table 2) are PotholeWorld only
        jobs += [Job(env_id, method, regime, i, s) for i in config.thetas() for s in config.seeds]
    return jobs


# --- the results file: a header on disk first, whole rows, one writer -------------------------

_HEADER = ",".join(COLUMNS)
LOCK_NAME = ".runs.lock"
"""The lock file a run holds in its results folder (`results_lock`)."""


def _scan_results(raw: bytes) -> tuple[list[dict], list[tuple[int, bytes]]]:
    """Split a results file into its rows and its bad lines `(line number, bytes)`.

    A line is bad when it is cut off (no final newline), is not UTF-8, has the wrong number of
    fields, or repeats the header; the first line must be the header (else it is bad too).
    """
    parts = raw.split(b"\n")
    rows: list[dict] = []
    bad: list[tuple[int, bytes]] = []
    for n, part in enumerate(parts[:-1], start=1):
        try:
            fields = next(csv.reader([part.decode("utf-8")]), [])
        except (UnicodeDecodeError, csv.Error):
            fields = []
        if fields == COLUMNS:
            if n != 1:
                bad.append((n, part + b"\n"))
        elif fields and fields[0] == "env" and n == 1:
            raise ValueError(
                f"the results file has the columns {fields}, not {COLUMNS}: it was written by "
                "another version; move it away or pass another --out"
            )
        elif len(fields) == len(COLUMNS) and all(fields[: len(KEY_COLUMNS)]):
            rows.append(dict(zip(COLUMNS, fields)))
        else:
            bad.append((n, part + b"\n"))
    if parts[-1]:
        bad.append((len(parts), parts[-1]))  # cut off: no newline, the write of this row never finished
    if raw and not raw.startswith(_HEADER.encode()):
        bad.insert(0, (0, b""))  # marks "no header"; `repair_results` writes one
    return rows, bad


def read_rows(path: Path) -> list[dict]:
    """Return the rows of a results CSV (empty if it does not exist); bad lines are skipped with a warning.

    Reading never changes the file; a run (`repair_results`) moves bad lines to `<file>.damaged`.
    """
    path = Path(path)
    if not path.exists():
        return []
    rows, bad = _scan_results(path.read_bytes())
    lines = [n for n, _ in bad if n]
    if lines:
        warnings.warn(
            f"{path}: skipped {len(lines)} torn or malformed line(s) (line {_numbers(lines)}); "
            "the next run moves them to a .damaged file and redoes their runs",
            stacklevel=2,
        )
    return rows


def _numbers(lines: list[int]) -> str:
    return ", ".join(map(str, lines[:10])) + (", ..." if len(lines) > 10 else "")


def repair_results(path: Path) -> list[dict]:
    """Make `path` a well-formed results CSV and return its rows.

    Writes the header (flushed and fsynced) if the file is missing or empty; moves every bad line
    (see `_scan_results`: a row cut off by a kill, a header in the middle) to `<path>.damaged`
    with a warning, appending there, never deleting. Call it only while holding `results_lock`.
    """
    path = Path(path)
    for stray in path.parent.glob(".*.tmp"):  # a `write_atomic` killed before its rename; we hold the lock
        stray.unlink(missing_ok=True)
    raw = path.read_bytes() if path.exists() else b""
    rows, bad = _scan_results(raw)
    if raw and not bad:
        return rows
    moved = [(n, line) for n, line in bad if n]
    if moved:
        damaged = path.with_name(path.name + ".damaged")
        with damaged.open("ab") as handle:
            handle.write(b"".join(line if line.endswith(b"\n") else line + b"\n" for _, line in moved))
            handle.flush()
            os.fsync(handle.fileno())
        lines = _numbers([n for n, _ in moved])
        warnings.warn(
            f"{path}: moved {len(moved)} torn or malformed line(s) (line {lines}) to {damaged}; "
            "their runs will be redone",
            stacklevel=2,
        )
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(path, text.getvalue())
    return rows


def _row_bytes(row: dict) -> bytes:
    text = io.StringIO()
    csv.DictWriter(text, fieldnames=COLUMNS).writerow(row)
    return text.getvalue().encode("utf-8")


def append_row(fd: int, row: dict) -> None:
    """Append one CSV row to the open file `fd` whole: one write, then fsync.

    A failed write (a full disk) is cut back to where the row began, and the `OSError` says the
    row was not saved.
    """
    data, start = _row_bytes(row), os.lseek(fd, 0, os.SEEK_END)
    try:
        view = memoryview(data)
        while view:  # one write unless the system writes part of it (then the rest; a kill there tears it)
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, start)
        raise OSError(
            e.errno,
            f"the row of {row.get('method')} on {row.get('env')} was not saved "
            f"({e.strerror}); rerun the command to redo it",
        ) from e


def _lock(fd: int) -> None:
    """Take an exclusive advisory lock on `fd` without waiting (`OSError` if another process holds it)."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


class ResultsLocked(RuntimeError):
    """Another run holds the results folder's lock."""


_HELD: set[str] = set()
"""The lock files this process holds (resolved paths)."""


@contextlib.contextmanager
def results_lock(out: Path) -> Iterator[Path]:
    """Hold the lock of results folder `out` (`<out>/.runs.lock`) for one run; yield the lock file.

    Raises `ResultsLocked` naming the holder (pid, host, start, command) when another run has it.
    The system drops the lock when the holder ends, even by kill -9, so it never goes stale.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    key = str(path.resolve())
    if key in _HELD:  # this process holds it already (`main` around `run_all`): re-entrant
        yield path
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            _lock(fd)
        except OSError:
            holder = path.read_text(errors="replace").strip() or "a process that has not written its name yet"
            raise ResultsLocked(
                f"{out} is in use by another run ({holder}); wait for it to finish, or pass another --out"
            ) from None
        command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv and sys.argv[0] else "python"
        os.ftruncate(fd, 0)
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}, started {started}: {command}\n".encode())
        _HELD.add(key)
        try:
            yield path
        finally:
            _HELD.discard(key)
    finally:
        os.close(fd)  # releases the lock


def _valid_viper(entry: Any, env_id: str) -> bool:
    try:
        from_json(entry, env_id)
    except ValueError:
        return False
    return True


def _valid_bounds(entry: Any) -> bool:
    if not isinstance(entry, dict):
        return False
    values = [entry.get(k) for k in ("v_min", "v_max")]
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values)


def _drop_invalid(entries: dict, valid: Callable[[str, Any], bool], path: Path) -> dict:
    """Return `entries` without the ones `valid(key, entry)` rejects, warning that they are recomputed."""
    bad = [k for k, v in entries.items() if not valid(k, v)]
    if bad:
        warnings.warn(f"{path}: entries {bad[:10]} are not valid; they will be recomputed", stacklevel=3)
    return {k: v for k, v in entries.items() if k not in bad}


def ensure_viper(
    envs: Iterable[str],
    config: ExperimentConfig,
    references: Path,
    parallel: Callable[[Iterable], Iterable],
    progress: bool = True,
) -> dict[str, str]:
    """Return `{"env/seed": tree JSON}` of the VIPER baseline, computing and caching missing ones."""
    from tqdm.auto import tqdm

    path, settings = references / "viper.json", json.loads(json.dumps(config.viper))
    viper = _drop_invalid(_load_cache(path, settings), lambda k, v: _valid_viper(v, k.split("/")[0]), path)
    missing = [(e, s) for e in envs for s in config.seeds if f"{e}/{s}" not in viper]
    calls = (delayed_call(_viper_entry, e, s, settings) for e, s in missing)
    bar = dict(total=len(missing), desc="VIPER trees", disable=not missing or not progress)
    for e, s, tree in tqdm(parallel(calls), **bar):
        viper[f"{e}/{s}"] = tree
        _save_json(path, settings, viper)
    return viper


def ensure_references(
    env_id: str,
    thetas: Iterable[int],
    config: ExperimentConfig,
    references: Path,
    viper: dict[str, str],
    parallel: Callable[[Iterable], Iterable],
    progress: bool = True,
) -> dict[str, dict]:
    """Return `{theta_index: bounds}` for `env_id`, computing and caching the missing thetas."""
    from tqdm.auto import tqdm

    path = references / f"{env_id}.json"
    valid = lambda k, v: k.isdigit() and _valid_bounds(v)  # noqa: E731
    entries = _drop_invalid(_load_cache(path, config.settings()), valid, path)
    known = [from_json(viper[f"{env_id}/{s}"]) for s in config.seeds]
    missing = sorted(set(thetas) - {int(k) for k in entries})
    calls = (delayed_call(_reference_entry, env_id, i, config, known) for i in missing)
    bar = dict(total=len(missing), desc=f"references {env_id}", disable=not missing or not progress)
    for i, entry in tqdm(parallel(calls), **bar):
        entries[str(i)] = entry
        _save_json(path, config.settings(), entries)
    return entries


def delayed_call(function: Callable, *args: Any) -> Any:
    """`joblib.delayed(function)(*args)`."""
    from joblib import delayed

    return delayed(function)(*args)


def as_finished(jobs: int | None = None, backend: Any = None) -> Callable[[Iterable], Iterator]:
    """Return `run(calls)`: a generator of the joblib `calls`' results, each as soon as it is ready.

    `backend` None (and `jobs` None) leaves the choice to joblib: its default (loky), or the
    enclosing `joblib.parallel_config`. Backends that cannot stream results (multiprocessing,
    ray) run the calls in chunks of two per worker, in order, so results still arrive while the
    sweep runs and a kill loses at most the chunk in flight.
    """
    from joblib import Parallel, parallel_config

    _register(backend)
    chosen = contextlib.nullcontext() if backend is None else parallel_config(backend=backend)
    with chosen:  # a backend name through parallel_config, which also knows "dask"
        try:
            return Parallel(n_jobs=jobs, return_as="generator_unordered")
        except ValueError as e:
            if "return_as" not in str(e):
                raise
        ordered = Parallel(n_jobs=jobs)

    def run(calls: Iterable) -> Iterator:
        calls = iter(calls)
        with ordered:  # one pool for every chunk
            size = 2 * max(1, ordered._effective_n_jobs())
            while chunk := list(itertools.islice(calls, size)):
                yield from ordered(chunk)

    return run


@contextlib.contextmanager
def cluster(backend: str | None, scheduler: str | None = None, jobs: int | None = None) -> Iterator[str]:
    """Connect to the cluster `backend` runs on for one command, or start a local one; yield what it is.

    dask: a `distributed.Client` of the scheduler at `scheduler` (e.g. "tcp://host:8786"), else of a
    `LocalCluster` of `jobs` single-threaded worker processes (all cores for None or -1). ray:
    `ray.init(address=scheduler)` (e.g. "auto" on a ray cluster's node), else a local ray with
    `jobs` CPUs. Other backends need no cluster (`scheduler` must be None).
    """
    if backend not in ("dask", "ray"):
        if scheduler:
            raise ValueError(f"a scheduler address needs backend dask or ray, got backend {backend!r}")
        yield backend or "joblib's default backend"
        return
    workers = jobs if jobs is not None and jobs > 0 else None
    if backend == "dask":
        from distributed import Client, LocalCluster

        if scheduler:
            with Client(scheduler) as client:
                yield f"dask scheduler {client.scheduler.address}"
            return
        with (
            LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=None) as local,
            Client(local) as client,
        ):
            yield f"a dask LocalCluster of {len(client.scheduler_info()['workers'])} workers"
        return
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=scheduler, num_cpus=None if scheduler else workers, log_to_driver=False)
    try:
        yield f"ray at {scheduler}" if scheduler else "a local ray instance"
    finally:
        if started:
            ray.shutdown()


def run_all(
    command: str,
    envs: Sequence[str],
    config: ExperimentConfig,
    out: Path,
    references: Path,
    jobs: int | None = None,
    backend: Any = None,
    progress: bool = True,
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
        calls = (
            delayed_call(
                run_job, j, config, bounds[j.env_id][str(j.theta_index)], viper[f"{j.env_id}/{j.seed}"]
            )
            for j in todo
        )
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            for row in tqdm(parallel(calls), total=len(todo), desc="runs", disable=not progress):
                append_row(fd, row)
        finally:
            os.close(fd)
    return read_rows(path)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run what `command` needs, then write tables and plots to the results folder."""
    parser = argparse.ArgumentParser(
        prog="python -m pastel_lite.experiments", description=__doc__.splitlines()[0]
    )
    parser.add_argument("command", choices=["table2", "table3", "figure2", "curves", "all"])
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
                args.command, envs, config, out, references, args.jobs, args.backend, not args.no_progress
            )
            write_report(rows, out, config)  # under the lock: no second run starts while it is written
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
        _register(name)
    except ImportError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    known = sorted({*BACKENDS, *EXTERNAL_BACKENDS, "ray"})
    if name not in known:
        raise argparse.ArgumentTypeError(f"unknown joblib backend {name!r}; use one of {', '.join(known)}")
    return name


def _register(backend: Any) -> None:
    """Make joblib know `backend` "ray" (registered on request) or "dask" (needs dask's distributed)."""
    if backend == "ray":
        try:
            from ray.util.joblib import register_ray
        except ImportError:
            raise ImportError("the ray backend needs ray (pip install 'pastel-lite[ray]')") from None
        register_ray()
    elif backend == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ImportError(
                "the dask backend needs dask's distributed scheduler installed "
                "(pip install 'pastel-lite[dask]')"
            ) from None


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
