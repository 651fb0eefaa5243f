"""Scores for people the feature map cannot describe: a satisficer and a person with a hidden taste.

The paper's metric needs a person's utility to be `theta @ f`, with reference bounds searched for
that `theta`. Two of the simulated people have no such utility:

- the **satisficer** (`users.LexicographicUser`) decides by a threshold, then a tie-break: "the
  feature I care most about must reach 90 % of the best known; then the most of my second".
  Its score is the chosen tree's **share of known trees it beats** under its own rule (a tie
  counts half): 1 when no known tree is better.
- the **hidden taste** (`users.HiddenFeatureUser`) adds `weight * hidden(tree)` to
  `theta @ f`, where `hidden` is something the four features do not contain: on CartPole how
  close the cart stays to the centre, on PotholeWorld the share of the road driven in the middle
  lane. Its score is that utility normalised between the worst and the best **known tree**.

The **known trees** of an env stand in for the reference searches: every tree the strongest-
bounds search kept (its shared trees and each theta's best and worst, for all 35 true
preferences), Π0 and the corner trees, in a fixed order. Everything here is deterministic:
features from the metric's fixed evaluation, the hidden feature from its own fixed episodes.

A run scores the hidden taste between the known trees, like a sweep's rows with the sweep's
reference bounds. The reports rescore it with the **hidden taste's strongest bounds**
(`offer_hidden`, stored as each theta's `"hidden"` entry in the strongest-bounds file): the worst
and best of the known trees, of every tree a committed run chose and of the trees earlier offers
kept, so no run beats its bound and no bound forgets a better tree.

    python -m pastel_lite.person_scores --offer-runs RESULTS --out REFERENCES
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import numpy as np

from pastel_lite import _worker_cache, seeding
from pastel_lite.envs import CARTPOLE, ENV_IDS, env_info
from pastel_lite.experiment_grid import PEOPLE, priorities
from pastel_lite.json_cache import REFERENCES, load_json, save_json
from pastel_lite.metric import extreme_trees, normalize, score_features
from pastel_lite.rollout import rollout_rows, rollout_trees
from pastel_lite.strongest_bounds import (
    RESULTS,
    SearchSettings,
    complete_strongest,
    load_strongest,
    run_trees,
    strongest_path,
)
from pastel_lite.tree_formats import from_json, to_json
from pastel_lite.trees import Tree, compile_trees, validate
from pastel_lite.users import LexicographicUser

__all__ = [
    "HIDDEN_EPISODES",
    "hidden_feature",
    "hidden_utilities",
    "known_trees",
    "offer_hidden",
    "own_score",
    "satisficer",
    "satisficer_score",
]

HIDDEN_EPISODES = 10
"""Episodes (from `seeding.HIDDEN_SEED`) the hidden feature is measured on."""
_X_LIMIT = 2.4  # CartPole-v1 ends an episode when |cart position| > 2.4


@lru_cache(maxsize=4)
def known_trees(env_id: str) -> tuple[Tree, ...]:
    """Return the env's known trees: the strongest-bounds search's (every theta), Π0, the corners.

    Distinct, in a fixed order (by theta index, then Π0, then the corner trees). Raises
    `ValueError` if the shipped strongest bounds of `env_id` are missing or incomplete.
    """
    entries = load_strongest(REFERENCES).get(env_info(env_id).env_id)  # env_info: unknown ids raise
    if entries is None:
        raise ValueError(
            f"no complete strongest-bounds file for {env_id} in {REFERENCES}; "
            "rebuild it with `make references`"
        )
    return _known(env_id, entries)


def _known(env_id: str, entries: dict) -> tuple[Tree, ...]:
    """The known trees of `env_id` from its strongest-bounds `entries` (see `known_trees`)."""
    found: dict[Tree, None] = {}
    for key in sorted(entries, key=int):
        entry = entries[key]
        for text in [entry["tree_max"], entry["tree_min"], *entry.get("shared", [])]:
            found.setdefault(from_json(text), None)
    for tree in [*_worker_cache.population(env_id).trees, *extreme_trees(env_id)]:
        found.setdefault(tree, None)
    return tuple(found)


_HIDDEN: dict[tuple[str, Tree], float] = {}


def hidden_feature(trees: Sequence[Tree], env_id: str) -> np.ndarray:
    """Return the hidden feature of each tree in [0, 1] `(m,)`, on `HIDDEN_EPISODES` fixed episodes.

    CartPole: `1 - mean |cart position| / 2.4` over every state the tree acts on (1: the cart
    never leaves the centre). PotholeWorld: the share of the road driven in the middle lane.
    Trees not seen before are rolled out together in one batch; every value is remembered.
    """
    env_id = env_info(env_id).env_id
    new = list(dict.fromkeys(t for t in trees if (env_id, t) not in _HIDDEN))
    if new and env_id == CARTPOLE:
        table = compile_trees([validate(t, env_id) for t in new])
        tree_of_row = np.repeat(np.arange(len(new)), HIDDEN_EPISODES)
        seeds = seeding.HIDDEN_SEED + np.tile(np.arange(HIDDEN_EPISODES), len(new))
        out, states = rollout_rows(lambda obs, rows: table.act(tree_of_row[rows], obs), env_id, seeds, True)
        tree_of_state = np.repeat(tree_of_row, out["lengths"])
        distance = np.bincount(tree_of_state, np.abs(states[:, 0]), len(new)) / np.bincount(
            tree_of_state, minlength=len(new)
        )
        _HIDDEN.update({(env_id, t): float(1.0 - d / _X_LIMIT) for t, d in zip(new, distance)})
    elif new:
        lanes = rollout_trees(new, env_id, HIDDEN_EPISODES, seed=seeding.HIDDEN_SEED).lane_distance.sum(
            axis=1
        )
        share = np.divide(lanes[:, 1], lanes.sum(axis=1), out=np.zeros(len(new)), where=lanes.sum(axis=1) > 0)
        _HIDDEN.update({(env_id, t): float(x) for t, x in zip(new, share)})
    return np.array([_HIDDEN[env_id, t] for t in trees])


def hidden_utilities(
    env_id: str, theta: np.ndarray, weight: float, trees: Sequence[Tree], episodes: int = 100
) -> np.ndarray:
    """Return the hidden-taste utilities `theta @ f + weight * hidden_feature(tree)` of `trees` `(m,)`.

    `f` are the metric's fixed features (`episodes` episodes), as every method is scored with.
    """
    F = score_features(env_id, trees, episodes)
    return F @ np.asarray(theta, float) + weight * hidden_feature(trees, env_id)


@lru_cache(maxsize=128)
def _hidden_bounds(
    env_id: str, theta: tuple[float, ...], weight: float, episodes: int
) -> tuple[float, float]:
    u = hidden_utilities(env_id, np.array(theta), weight, known_trees(env_id), episodes)
    return float(u.min()), float(u.max())


@lru_cache(maxsize=8)
def _best_known(env_id: str, episodes: int) -> np.ndarray:
    return score_features(env_id, known_trees(env_id), episodes).max(axis=0)


def satisficer(env_id: str, theta: np.ndarray, share: float, episodes: int = 100) -> LexicographicUser:
    """Return the satisficer with `theta`'s priorities: its top feature must reach `share` of the best
    known tree's, then the more of its second feature wins (ties in `theta`: lower index first)."""
    first, second = priorities(theta)
    return LexicographicUser([(first, share * float(_best_known(env_id, episodes)[first]))], last=second)


def satisficer_score(
    env_id: str, person: LexicographicUser, trees: Sequence[Tree], episodes: int = 100
) -> np.ndarray:
    """Return each tree's share of known trees it beats under `person`'s rule (a tie counts half)."""
    known = score_features(env_id, known_trees(env_id), episodes)
    F = score_features(env_id, trees, episodes)
    return np.array([person.preference(f, known).mean() for f in F])


def own_score(
    kind: str, value: float, env_id: str, theta: np.ndarray, trees: Sequence[Tree], episodes: int = 100
) -> tuple[np.ndarray, np.ndarray, dict, np.ndarray]:
    """Return `(clipped, raw, bounds, utilities)` of `trees` under person `kind` ("hidden" with
    weight `value`, or "satisficer" with bar `value`) built on `theta`; a satisficer's utility is
    its score, between bounds 0 and 1."""
    if kind == "hidden":  # normalised between the worst and the best known tree
        lo, hi = _hidden_bounds(env_id, tuple(float(x) for x in theta), float(value), episodes)
        u, bounds = hidden_utilities(env_id, theta, value, trees, episodes), dict(v_min=lo, v_max=hi)
        return (*normalize(u, bounds), bounds, u)
    if kind == "satisficer":
        share = satisficer_score(env_id, satisficer(env_id, theta, value, episodes), trees, episodes)
        return share, share, dict(v_min=0.0, v_max=1.0), share
    raise ValueError(f"no own score for a person of kind {kind!r}; use 'hidden' or 'satisficer'")


def offer_hidden(
    env_id: str, out: Path, results: Path = RESULTS, settings: SearchSettings | None = None
) -> tuple[dict, int]:
    """Store each theta's hidden-taste bounds in `env_id`'s complete strongest-bounds file in `out`.

    Each entry gains `"hidden"`: the weight (`PEOPLE["hidden"]`), `v_min`/`v_max` of
    `theta @ f + weight * hidden` over the known trees, every tree the runs in `results/runs.csv`
    chose and the trees the file's hidden bounds (of this weight) already hold, their trees, and
    where each came from ("known tree", the run, or the earlier label). So a bound never moves to
    a weaker tree when a rerun's runs stop choosing the tree that set it, and offering the same
    runs again changes nothing. Returns the entries and how many bounds a tree beyond the known
    trees set. Raises `ValueError` without a complete file.
    """
    settings = settings or SearchSettings()
    path, key = strongest_path(out, env_id), settings.settings()
    doc = load_json(path, key)
    if not complete_strongest(doc):
        raise ValueError(
            f"{path} is not a complete search of {env_id}; run the search first (make references)"
        )
    weight = PEOPLE["hidden"][1]
    labelled: dict[Tree, str] = dict.fromkeys(_known(env_id, doc["thetas"]), "known tree")
    for tree, label in run_trees(env_id, results).items():
        labelled.setdefault(tree, label)
    for _, e in sorted(doc["thetas"].items(), key=lambda kv: int(kv[0])):  # what the file already holds
        held = e.get("hidden")
        if held is not None and held["weight"] == weight:
            for side in ("max", "min"):
                labelled.setdefault(from_json(held[f"tree_{side}"]), held[f"found_{side}"])
    trees, labels = list(labelled), list(labelled.values())
    F = score_features(env_id, trees, settings.score_episodes)
    h = weight * hidden_feature(trees, env_id)
    entries, moved = {}, 0
    for k, e in doc["thetas"].items():
        u = F @ np.asarray(e["theta"], dtype=float) + h
        hi, lo = int(np.argmax(u)), int(np.argmin(u))  # the first of ties: known trees come first
        moved += (labels[hi] != "known tree") + (labels[lo] != "known tree")
        hidden = dict(
            weight=weight,
            v_max=float(u[hi]),
            v_min=float(u[lo]),
            tree_max=to_json(trees[hi], env_id),
            tree_min=to_json(trees[lo], env_id),
            found_max=labels[hi],
            found_min=labels[lo],
        )
        entries[k] = dict(e, hidden=hidden)
    if entries != doc["thetas"]:
        save_json(path, key, dict(doc, thetas=entries))
    return entries, moved


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: store the hidden taste's strongest bounds from a results folder's runs."""
    parser = argparse.ArgumentParser(
        prog="python -m pastel_lite.person_scores",
        description="Store each theta's hidden-taste bounds (the known trees and every tree the runs "
        "chose) in the strongest-bounds files of a references folder.",
    )
    parser.add_argument("--env", choices=ENV_IDS, action="append", help="default: both")
    parser.add_argument("--out", type=Path, required=True, help="the references folder to update")
    parser.add_argument(
        "--offer-runs",
        type=Path,
        metavar="RESULTS",
        default=RESULTS,
        help="the results folder to take trees from",
    )
    parser.add_argument(
        "--if-complete",
        action="store_true",
        help="skip an env whose strongest-bounds search is not complete yet (as make references does)",
    )
    args = parser.parse_args(argv)
    start = time.monotonic()
    for env_id in args.env or list(ENV_IDS):
        path = strongest_path(args.out, env_id)
        if args.if_complete and not complete_strongest(load_json(path, SearchSettings().settings())):
            print(f"{env_id}: skipped, {path} is not a complete search yet")
            continue
        try:
            _, moved = offer_hidden(env_id, args.out, args.offer_runs)
        except ValueError as e:
            parser.exit(1, f"{parser.prog}: error: {e}\n")
        print(f"{env_id}: {moved} hidden-taste bounds set by a run's tree in {path}")
    print(f"this command took {time.monotonic() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
