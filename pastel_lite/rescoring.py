"""Scores of the results rows under other bounds: the strongest known, or the best any row reached.

Both are exact from the rows: a run's final score is a linear function of its chosen tree's
utility (`utility` column), and so is each point of its learning curve (`curve_utility`; rows
written before that column existed keep the curve they were written with). Rows of a person
scored by their own utility (`experiment_grid.own_scored`) keep their score, but for the hidden
taste, whose utility is linear too: it is rescored with the bounds' `"hidden"` entry when it has one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np

from pastel_lite.experiment_grid import PEOPLE, own_scored

__all__ = ["best_known_scores", "rescored"]


def rescored(rows: Sequence[dict], bounds: dict[str, dict[str, dict]]) -> list[dict]:
    """Return `rows` scored with `bounds` (`{env: {theta_index: {"v_min", "v_max"}}}`) where it has them.

    A run's final score is `(utility - v_min) / (v_max - v_min)` of its chosen tree's utility, so
    it is exact from the row; the score it was written with stays as `score_sweep` (the sweep's
    reference bounds, `v_min_sweep`/`v_max_sweep`). The per-query `curve` is rescored the same way
    from `curve_utility` (the written one stays as `curve_sweep`); a row without `curve_utility`
    keeps its curve. A row scored by its person's own utility gains `score_theta`: its chosen
    tree's score under theta alone, from its features `f0..` (theta's utility is not its
    `utility`). It keeps its score and curve, but for a hidden-taste row whose bounds carry a
    `"hidden"` entry of its weight (`person_scores.offer_hidden`): that row is rescored the same
    way with those bounds (its `utility` and `curve_utility` are the person's own).
    """
    out = []
    for r in rows:
        b = bounds.get(r["env"], {}).get(str(r["theta_index"]))
        if b is None:
            out.append(dict(r))
            continue
        if own_scored(r["regime"]):
            theta = np.array([float(x) for x in r["theta"].split(",")])
            utility = float(np.array([float(r[f"f{j}"]) for j in range(len(theta))]) @ theta)
            r = dict(r, score_theta=repr(float(np.clip(_raw(utility, b), 0.0, 1.0))))
            kind, weight = PEOPLE[r["regime"]]
            hidden = b.get("hidden")
            if kind != "hidden" or hidden is None or hidden["weight"] != weight:
                out.append(r)
                continue
            b = hidden  # the hidden taste's utility is linear in the row's `utility` too
        out.append(_rescored_row(r, b))
    return out


def _rescored_row(r: dict, b: dict) -> dict:
    """Row `r` with its score, raw score, clipped flag and curve under `b`; the old ones as `*_sweep`."""
    raw = _raw(float(r["utility"]), b)
    curve = {}
    if r.get("curve_utility"):  # each query's recommendation, like the final score
        points = [round(float(np.clip(_raw(u, b), 0.0, 1.0)), 5) for u in json.loads(r["curve_utility"])]
        curve = dict(curve=json.dumps(points), curve_sweep=r["curve"])
    return dict(
        r,
        **curve,
        score=repr(float(np.clip(raw, 0.0, 1.0))),
        raw_score=repr(float(raw)),
        clipped=str(int(not 0.0 <= raw <= 1.0)),
        v_min=repr(float(b["v_min"])),
        v_max=repr(float(b["v_max"])),
        score_sweep=r["score"],
        v_min_sweep=r["v_min"],
        v_max_sweep=r["v_max"],
    )


def _raw(utility: float, b: dict) -> float:
    return (utility - b["v_min"]) / max(b["v_max"] - b["v_min"], 1e-12)


def best_known_scores(rows: Sequence[dict]) -> np.ndarray:
    """Return each row's score with bounds widened to the best and worst utility any row reached.

    Per (env, true preference), `v_max` becomes the larger of the reference EAs' and every chosen
    tree's utility (`v_min` likewise), so no run scores above 1: the sensitivity of the tables to a
    reference EA that a run beat.
    """
    keys = [(r["env"], r["theta_index"]) for r in rows]
    utility = [float(r["utility"]) for r in rows]
    hi: dict[tuple[str, str], float] = {}
    lo: dict[tuple[str, str], float] = {}
    for r, key, u in zip(rows, keys, utility):
        hi[key] = max(hi.get(key, -np.inf), u, float(r["v_max"]))
        lo[key] = min(lo.get(key, np.inf), u, float(r["v_min"]))
    return np.array([(u - lo[k]) / (hi[k] - lo[k]) if hi[k] > lo[k] else 1.0 for k, u in zip(keys, utility)])
