"""The strongest known reference bounds: a long offline search per true preference, resumable.

The metric's `v_max(theta)` should be a value no method can beat. The reference EAs of a sweep
(`metric.reference_bounds`: 4 EAs of 32 trees for 30 generations) are beaten by some run on a
third of CartPole's preferences, so this search spends far more on each `theta` and sign:

1. **Seeds**: Π0, the structural corner trees, the committed VIPER trees, every tree any method's
   committed run chose (`results/runs.csv`), the bounds' trees of the committed references, and
   on PotholeWorld the exact solver's optimal tree (`pothole_solver.oracle_tree`) and its lanes
   for every preference and its opposite (`solver_trees`).
2. **Search**: `restarts` EAs for `theta` and as many for `-theta`, each from the top trees of the
   seeds under its sign, with its own stream (`seeding.strongest_stream`), run together so each
   generation is one batched evaluation. The EAs select on the adaptive evaluation, as every EA
   here does; each EA's final population is then scored with the metric's own fixed evaluation
   (`metric.score_features`), so the bounds are values the metric itself gives.
3. **Sharing** (`share_trees`): once every `theta` is done, the best `keep` trees of every search
   are scored under every other `theta`, so a tree found for one preference can set another's bound.

Each `theta`'s entry is saved (atomically, with its `v_max`/`v_min`, their trees, where each came
from and the seconds it took) as soon as it is found, and a rerun skips the entries it has, so
the search can be spread over several runs (`--hours` stops starting new ones after a budget).
`--offer-runs RESULTS` searches nothing: it raises a complete file's bounds with every tree the
runs in `RESULTS` chose and the solver's trees (`offer_runs`), for after a rerun of the grid.
An entry's `found_max` / `found_min` say where its tree was first found; an offer moves a bound only to a
better tree, so a run it names may choose another tree after a later rerun.
`make references` runs it into the package's references folder; `make reproduce` only reads it.

    python -m pastel_lite.strongest_bounds --env CartPole-v1 --jobs 2 --hours 2 --out DIR
    python -m pastel_lite.strongest_bounds --env PotholeWorld-v0 --offer-runs RESULTS --out DIR
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pastel_lite import _worker_cache, seeding
from pastel_lite.envs import ENV_IDS, POTHOLE, env_info
from pastel_lite.evaluate import Evaluator
from pastel_lite.evolve import EvolveConfig, generation, init_populations
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.json_cache import REFERENCES, load_json, save_json
from pastel_lite.metric import bounds_entry, extreme_trees, score_features
from pastel_lite.runs_file import read_rows
from pastel_lite.tree_formats import from_json, to_json
from pastel_lite.trees import Tree

__all__ = [
    "SearchSettings",
    "complete_strongest",
    "ensure_strongest",
    "offer_runs",
    "offer_trees",
    "run_trees",
    "search_theta",
    "seed_trees",
    "share_trees",
    "solver_trees",
    "strongest_path",
]

RESULTS = REFERENCES.parent / "results"


@dataclass(frozen=True)
class SearchSettings:
    """The budget of the strongest-bounds search (part of its file's key: other settings, other file)."""

    restarts: int = 4
    """EAs per sign of each theta, each with its own stream."""
    ea: EvolveConfig = field(default_factory=lambda: EvolveConfig(population=64, elitism=8, generations=150))
    """Each EA: population, elitism and generations (the sweep's reference EAs: 32, 4, 30)."""
    keep: int = 8
    """Best trees per (theta, sign) search offered to every other theta in `share_trees`."""
    score_episodes: int = 100
    """Episodes of the metric's fixed evaluation that the bounds are measured with."""

    def settings(self) -> dict:
        """The JSON-able key of a strongest-bounds file."""
        fields = {**dataclasses.asdict(self), "ea": self.ea.settings()}
        return json.loads(json.dumps(dict(search="strongest-1", **fields)))


def strongest_path(folder: Path, env_id: str) -> Path:
    """The file of `env_id`'s strongest bounds in `folder`."""
    return Path(folder) / f"strongest-{env_id}.json"


def load_strongest(references: Path = REFERENCES, settings: SearchSettings | None = None) -> dict:
    """Return `{env: {theta_index: {"v_min", "v_max", ...}}}` of every env whose search is complete.

    Complete: every true preference searched and the trees shared (`share_trees`), with `settings`
    (default `SearchSettings()`); an env still being searched is left out, so its runs keep the
    sweep's bounds.
    """
    key, out = (settings or SearchSettings()).settings(), {}
    for env_id in ENV_IDS:
        doc = load_json(strongest_path(references, env_id), key)
        if complete_strongest(doc):
            out[env_id] = doc["thetas"]
    return out


def complete_strongest(doc: dict) -> bool:
    """Whether a strongest-bounds file's contents have every true preference, their trees shared."""
    return bool(doc.get("shared")) and len(doc.get("thetas", {})) == len(true_preferences())


def run_trees(env_id: str, results: Path) -> dict[Tree, str]:
    """Every tree the runs in `results/runs.csv` chose for `env_id`, labelled by the first run that did."""
    labelled: dict[Tree, str] = {}
    for row in read_rows(Path(results) / "runs.csv"):
        if row["env"] == env_id:
            label = f"{row['method']} run ({row['regime']}, theta {row['theta_index']}, seed {row['seed']})"
            labelled.setdefault(from_json(row["tree"]), label)
    return labelled


def seed_trees(
    env_id: str, results: Path = RESULTS, references: Path = REFERENCES
) -> tuple[list[Tree], list[str]]:
    """Return every known tree of `env_id` the search starts from, and where each came from."""
    labelled: dict[Tree, str] = {}

    def add(trees: Sequence[Tree], label: str) -> None:
        for tree in trees:
            labelled.setdefault(tree, label)

    add(_worker_cache.population(env_id).trees, "Π0")
    add(extreme_trees(env_id), "corner tree")
    viper = load_json(Path(references) / "viper.json", _settings_of(Path(references) / "viper.json"))
    add([from_json(t) for k, t in sorted(viper.items()) if k.startswith(f"{env_id}/")], "VIPER")
    for tree, label in run_trees(env_id, results).items():
        add([tree], label)
    old = Path(references) / f"{env_id}.json"
    for key, entry in sorted(load_json(old, _settings_of(old)).items(), key=lambda kv: int(kv[0])):
        add([from_json(entry["tree_max"]), from_json(entry["tree_min"])], f"sweep reference, theta {key}")
    if env_id == POTHOLE:
        from pastel_lite.pothole_solver import oracle_tree

        add([oracle_tree()], "exact solver's optimum")
    for tree, label in zip(*solver_trees(env_id)):
        add([tree], label)
    return list(labelled), list(labelled.values())


def _settings_of(path: Path) -> dict:
    """The settings a JSON cache file was written with (so any committed cache can be read)."""
    return json.loads(path.read_text()).get("settings", {}) if path.exists() else {}


def search_theta(
    env_id: str, theta_index: int, seeds: Sequence[Tree], labels: Sequence[str], settings: SearchSettings
) -> dict:
    """Return the entry of true preference `theta_index`: the bounds, their trees and sources."""
    start = time.process_time()
    theta = true_preferences()[theta_index]
    rng = seeding.strongest_stream(theta_index)
    evaluator = Evaluator(env_id, seed=seeding.REFERENCE_SEED)
    dataset = _worker_cache.population(env_id).dataset
    seeds = list(seeds)
    F = evaluator.features(seeds)
    corner = np.array([lab == "corner tree" for lab in labels])
    signs, pops = [], []
    for r in range(settings.restarts):
        # restart 0 from every seed, 1 without the corner trees (they can hold an EA in place),
        # later ones from a random half of the seeds
        rows = np.arange(len(seeds)) if r == 0 else np.flatnonzero(~corner) if r == 1 else None
        if rows is None:
            rows = np.sort(rng.choice(len(seeds), size=max(len(seeds) // 2, 1), replace=False))
        for sign in (1.0, -1.0):
            signs.append(sign)
            pops += init_populations(
                sign * theta[None], [seeds[i] for i in rows], F[rows], settings.ea.population
            )
    thetas = np.array(signs)[:, None] * theta[None]
    for _ in range(settings.ea.generations):  # every EA in one batched evaluation per generation
        pops, _best = generation(thetas, pops, evaluator, dataset, rng, settings.ea)
    label = {t: s for t, s in zip(seeds, labels)}
    for k, pop in enumerate(pops):
        for tree in pop:
            label.setdefault(tree, f"search for {'+' if signs[k] > 0 else '-'}theta, restart {k // 2}")
    pool = list(dict.fromkeys(list(seeds) + [t for pop in pops for t in pop]))
    v = score_features(env_id, pool, settings.score_episodes) @ theta
    order = np.argsort(-v, kind="stable")
    shared = [pool[i] for i in order[: settings.keep]] + [pool[i] for i in order[::-1][: settings.keep]]
    hi, lo = int(order[0]), int(order[-1])  # the last of ties for the minimum, as the files were made
    return dict(
        bounds_entry(env_id, theta, pool, v, hi, lo),
        found_max=label[pool[hi]],
        found_min=label[pool[lo]],
        shared=[to_json(t, env_id) for t in shared],
        cpu_seconds=round(time.process_time() - start, 1),
    )


def share_trees(env_id: str, entries: dict, settings: SearchSettings) -> dict:
    """Return `entries` with each bound improved by the trees every other theta's search shared."""
    trees = list(dict.fromkeys(from_json(t) for e in entries.values() for t in e["shared"]))
    owner = {}
    for key, e in sorted(entries.items(), key=lambda kv: int(kv[0])):
        for t in e["shared"]:
            owner.setdefault(from_json(t), key)
    return offer_trees(env_id, entries, trees, [f"theta {owner[t]}'s search" for t in trees], settings)[0]


def offer_trees(
    env_id: str, entries: dict, trees: Sequence[Tree], labels: Sequence[str], settings: SearchSettings
) -> tuple[dict, int]:
    """Return `entries` with every bound that one of `trees` beats raised (or lowered) to it, with its
    label as where it was found, and how many bounds moved."""
    trees = list(trees)
    if not trees:
        return entries, 0
    F = score_features(env_id, trees, settings.score_episodes)
    out, moved = {}, 0
    for key, e in entries.items():
        theta = np.asarray(e["theta"])
        # one dot product per tree, as a run's `utility` is computed (`runs.run_job`): a bound a run's
        # tree sets is then that run's utility to the last bit (`F @ theta` may differ in it)
        v = np.array([float(f @ theta) for f in F])
        hi, lo = int(np.argmax(v)), int(np.argmin(v))
        e = dict(e)
        if v[hi] > e["v_max"]:
            e.update(v_max=float(v[hi]), tree_max=to_json(trees[hi], env_id), found_max=labels[hi])
            moved += 1
        if v[lo] < e["v_min"]:
            e.update(v_min=float(v[lo]), tree_min=to_json(trees[lo], env_id), found_min=labels[lo])
            moved += 1
        out[key] = e
    return out, moved


def solver_trees(env_id: str) -> tuple[list[Tree], list[str]]:
    """Return the exact solver's trees for every true preference and its opposite, and their labels.

    PotholeWorld: the lanes of `pothole_solver.preferred_lanes` for `theta` and `-theta` (solved
    exactly, not from the shared table) as trees; other envs have none.
    """
    if env_id != POTHOLE:
        return [], []
    from pastel_lite.pothole_solver import lanes_tree, preference_grid, preferred_lanes

    x = preference_grid()[:-1]  # the road, not its end
    thetas = true_preferences()
    trees, labels = [], []
    for sign, name in ((1.0, "+"), (-1.0, "-")):
        lanes, _ = preferred_lanes(sign * thetas, x[:, None], ratios=None)
        trees += [lanes_tree(x, row) for row in lanes]
        labels += [f"exact solver's lanes for {name}theta {i}" for i in range(len(thetas))]
    return trees, labels


def offer_runs(
    env_id: str, out: Path, results: Path = RESULTS, settings: SearchSettings | None = None
) -> tuple[dict, int]:
    """Raise `env_id`'s complete bounds in `out` with every tree the runs in `results` chose and the
    exact solver's trees (`solver_trees`); save them if any moved. Return the entries and the count.

    Minutes, not hours: after a rerun of the grid, the runs' trees (which the search took as seeds
    when it ran) may beat a bound, and the metric's bound must be a value no method beats.
    """
    settings = settings or SearchSettings()
    path, key = strongest_path(out, env_id), settings.settings()
    doc = load_json(path, key)
    if not complete_strongest(doc):
        raise ValueError(
            f"{path} is not a complete search of {env_id}; run the search first (make references)"
        )
    labelled: dict[Tree, str] = dict(zip(*solver_trees(env_id)))
    for tree, label in run_trees(env_id, results).items():
        labelled.setdefault(tree, label)
    entries, moved = offer_trees(env_id, doc["thetas"], list(labelled), list(labelled.values()), settings)
    if moved:
        save_json(path, key, dict(thetas=entries, shared=True))
    return entries, moved


def ensure_strongest(
    env_id: str,
    out: Path,
    settings: SearchSettings | None = None,
    thetas: Sequence[int] | None = None,
    jobs: int = 2,
    hours: float | None = None,
    progress: bool = True,
) -> dict:
    """Search every missing theta of `env_id` into `out`, saving each as found; return the entries.

    Stops starting new thetas after `hours`; once all 35 are there, applies `share_trees` once.
    """
    from tqdm.auto import tqdm

    from pastel_lite.parallel import as_finished, delayed_call

    env_info(env_id)
    settings = settings or SearchSettings()
    path, key = strongest_path(out, env_id), settings.settings()
    doc = load_json(path, key)
    entries, shared_done = dict(doc.get("thetas", {})), bool(doc.get("shared", False))
    todo = [
        i for i in (range(len(true_preferences())) if thetas is None else thetas) if str(i) not in entries
    ]
    deadline = None if hours is None else time.monotonic() + 3600 * hours
    seeds, labels = seed_trees(env_id)
    bar = tqdm(total=len(todo), desc=f"strongest bounds {env_id}", disable=not todo or not progress)
    while todo and (deadline is None or time.monotonic() < deadline):
        batch, todo = todo[: 2 * max(jobs, 1)], todo[2 * max(jobs, 1) :]
        calls = (delayed_call(search_theta, env_id, i, seeds, labels, settings) for i in batch)
        for entry in as_finished(jobs)(calls):
            i = int(np.flatnonzero(np.all(np.isclose(true_preferences(), entry["theta"]), axis=1))[0])
            entries[str(i)] = entry
            save_json(path, key, dict(thetas=entries, shared=False))
            bar.update()
    bar.close()
    if len(entries) == len(true_preferences()) and not shared_done:
        entries = share_trees(env_id, entries, settings)
        save_json(path, key, dict(thetas=entries, shared=True))
    return entries


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: search the missing thetas of each env, resumable (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=ENV_IDS, action="append", help="default: both")
    parser.add_argument("--out", type=Path, required=True, help="the references folder to write")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--hours", type=float, default=None, help="start no new theta after this")
    parser.add_argument(
        "--offer-runs",
        type=Path,
        metavar="RESULTS",
        help="no search: raise the complete bounds in --out with every tree the runs in RESULTS/runs.csv "
        "chose and the exact solver's trees (after a rerun of the grid; minutes)",
    )
    args = parser.parse_args(argv)
    start = time.monotonic()
    if args.offer_runs is not None:
        for env_id in args.env or list(ENV_IDS):
            try:
                _, moved = offer_runs(env_id, args.out, args.offer_runs)
            except ValueError as e:
                parser.exit(1, f"{parser.prog}: error: {e}\n")
            print(f"{env_id}: {moved} bounds moved in {strongest_path(args.out, env_id)}")
        print(f"this command took {time.monotonic() - start:.0f} s")
        return 0
    for env_id in args.env or list(ENV_IDS):
        left = None if args.hours is None else args.hours - (time.monotonic() - start) / 3600
        entries = ensure_strongest(env_id, args.out, jobs=args.jobs, hours=left)
        done = f"{len(entries)} of {len(true_preferences())} thetas"
        print(f"{env_id}: {done} in {strongest_path(args.out, env_id)}")
    print(f"this command took {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
