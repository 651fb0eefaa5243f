"""The experiments' tables: Tables 2 and 3 and the query-efficiency table, ours beside the paper's.

Pure functions of the results CSV's rows (`runs_file.read_rows`), so the tables can be rebuilt
from the shipped `pastel_lite/data/results/runs.csv` without rerunning anything.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence

import numpy as np

from pastel_lite.envs import CARTPOLE, ENV_IDS, POTHOLE
from pastel_lite.experiment_grid import ABLATIONS, PEOPLE, REGIME_LABELS
from pastel_lite.rescoring import best_known_scores
from pastel_lite.runs_file import KEY_COLUMNS

PAPER = {
    ("table2", POTHOLE, "beta10"): {
        "PASTEL": "0.9772 ± 0.0042",
        "RDPS": "0.8965 ± 0.0114",
        "VIPER": "0.7563 ± 0.0328",
    },
    ("table2", POTHOLE, "eps0.25"): {
        "PASTEL": "0.9496 ± 0.0089",
        "RDPS": "0.8431 ± 0.0160",
        "VIPER": "0.7563 ± 0.0328",
    },
    ("table3", POTHOLE): {
        "PASTEL": "0.9772 ± 0.0042",
        "PASTEL-DTEA": "0.9349 ± 0.0043",
        "PASTEL-ITER": "0.7158 ± 0.0470",
        "PASTEL-PFF": "0.9668 ± 0.0054",
        "PASTEL-CSS": "0.9707 ± 0.0052",
    },
    ("table3", CARTPOLE): {
        "PASTEL": "0.9865 ± 0.0028",
        "PASTEL-DTEA": "0.8872 ± 0.0204",
        "PASTEL-ITER": "0.9864 ± 0.0030",
        "PASTEL-PFF": "0.9642 ± 0.0081",
        "PASTEL-CSS": "0.9884 ± 0.0027",
    },
}
"""The paper's Tables 2 and 3 (its "easy" regime equals its main beta = 10 result, see notebook 11)."""


def unique_rows(rows: Sequence[dict]) -> list[dict]:
    """Return `rows` without repeated headers and with each run (`KEY_COLUMNS`) once, the first kept.

    Warns when it drops any: two runs into one folder, or a file joined by hand, would otherwise
    count a run twice (doubling n and shrinking the standard error).
    """
    seen: set[tuple[str, ...]] = set()
    out, repeats, headers = [], 0, 0
    for row in rows:
        key = tuple(str(row[c]) for c in KEY_COLUMNS)
        if key == KEY_COLUMNS:
            headers += 1
        elif key in seen:
            repeats += 1
        else:
            seen.add(key)
            out.append(row)
    if repeats or headers:
        warnings.warn(
            f"dropped {repeats} repeated run(s) and {headers} repeated header(s) from the rows; "
            "each run (env, method, regime, theta_index, seed) counts once",
            stacklevel=2,
        )
    return out


def summarize(rows: Sequence[dict]) -> dict[tuple[str, str, str], dict]:
    """Return `{(env, method, regime): {mean, se, n, clipped, curve (T,), cosine (T,)}}` of the rows.

    Each run counts once (`unique_rows`). `mean_sweep`/`se_sweep` are the same of `score_sweep`
    (the score with the sweep's reference bounds) for `rescored` rows, else equal to mean/se;
    `curve_sweep` likewise of `curve_sweep`, and `curve_rescored` says the curves were rescored. A
    group whose curves are rescored in some rows only (others lack `curve_utility`) has no curve:
    its points would mix two kinds of bounds.
    """
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for row in unique_rows(rows):
        groups.setdefault((row["env"], row["method"], row["regime"]), []).append(row)
    out = {}
    for key, group in groups.items():
        scores = np.array([float(r["score"]) for r in group])
        curves = [json.loads(r["curve"]) for r in group]
        curves_sweep = [json.loads(r.get("curve_sweep", r["curve"])) for r in group]
        mixed = len({"curve_sweep" in r for r in group}) > 1
        cosines = [json.loads(r["cosine"]) for r in group if r["cosine"] != "[]"]
        same = lambda xs: len({len(x) for x in xs}) == 1  # noqa: E731
        sweep = np.array([float(r.get("score_sweep", r["score"])) for r in group])
        out[key] = dict(
            mean_sweep=float(sweep.mean()),
            se_sweep=float(sweep.std(ddof=1) / np.sqrt(len(sweep))) if len(sweep) > 1 else float("nan"),
            mean=float(scores.mean()),
            n=len(scores),
            se=float(scores.std(ddof=1) / np.sqrt(len(scores))) if len(scores) > 1 else float("nan"),
            clipped=sum(int(r["clipped"]) for r in group),
            curve=np.mean(curves, axis=0) if same(curves) and not mixed else None,
            curve_sweep=np.mean(curves_sweep, axis=0) if same(curves) and not mixed else None,
            curve_rescored="curve_sweep" in group[0] and not mixed,
            cosine=np.mean(cosines, axis=0) if cosines and same(cosines) else None,
        )
    return out


def mean_se(stats: dict | None) -> str:
    """Return the table cell "mean ± s.e." of one `summarize` entry ("–" for None)."""
    if stats is None:
        return "–"
    return f"{stats['mean']:.4f} ± {stats['se']:.4f}"


def queries_to_reach(curve: np.ndarray | None, level: float = 0.95) -> int | None:
    """Return the first query t (1-based) from which the mean `curve` (T,) stays >= `level`, else None."""
    if curve is None:
        return None
    below = np.flatnonzero(np.asarray(curve) < level)
    t = 1 if below.size == 0 else int(below[-1]) + 2
    return t if t <= len(curve) else None


def markdown_tables(rows: Sequence[dict]) -> dict[str, str]:
    """Return the Markdown of Table 2, Table 3 and the query-efficiency table (ours beside the paper)."""
    rows = unique_rows(rows)
    rows = [r for r in rows if r["regime"] not in PEOPLE]  # the people have a table of their own
    stats = summarize(rows)
    strongest = any("score_sweep" in r for r in rows)  # `rescored` rows: the sweep's bounds beside
    envs = [e for e in ENV_IDS if any(k[0] == e for k in stats)]
    t2 = ["# Table 2: mean normalised score ± s.e. by user noise", ""]
    if strongest:
        t2 += [_STRONGEST_NOTE, ""]
    for env_id in envs:
        t2 += [
            f"## {env_id}",
            "",
            "| user noise | PASTEL | RDPS | VIPER | runs (clipped) "
            + ("| sweep bounds: PASTEL / RDPS / VIPER " if strongest else "")
            + "| paper PASTEL | paper RDPS | paper VIPER |",
            "|---|---|---|---|---|---|---|---|" + ("---|" if strongest else ""),
        ]
        for regime in REGIME_LABELS:
            cells = [stats.get((env_id, m, regime)) for m in ("PASTEL", "RDPS", "VIPER")]
            if not any(cells):
                continue
            paper = PAPER.get(("table2", env_id, regime), {})
            runs = "/".join(f"{c['n']} ({c['clipped']})" for c in cells if c)
            t2.append(
                f"| {REGIME_LABELS[regime]} | "
                + " | ".join(mean_se(c) for c in cells)
                + f" | {runs} | "
                + (
                    " / ".join(f"{c['mean_sweep']:.4f}" if c else "–" for c in cells) + " | "
                    if strongest
                    else ""
                )
                + " | ".join(paper.get(m, "–") for m in ("PASTEL", "RDPS", "VIPER"))
                + " |"
            )
        t2.append("")
    t3 = [
        "# Table 3: ablations, mean normalised score ± s.e. (β = 10)",
        "",
        "| method | " + " | ".join(f"{e} | paper {e}" for e in envs) + " |",
        "|---|" + "---|---|" * len(envs),
    ]
    for method in ABLATIONS:
        if not any((e, method, "beta10") in stats for e in envs):
            continue
        t3.append(
            f"| {method} | "
            + " | ".join(
                f"{mean_se(stats.get((e, method, 'beta10')))} | "
                + PAPER.get(("table3", e), {}).get(method, "–")
                for e in envs
            )
            + " |"
        )
    if strongest:  # the second table: the sweep's bounds
        other = {k: dict(c, mean=c["mean_sweep"], se=c["se_sweep"]) for k, c in stats.items()}
        t3 += ["", _STRONGEST_NOTE, "", "## The same runs scored with the sweep's reference bounds", ""]
    else:  # the second table: best-known bounds
        other = summarize([dict(r, score=s) for r, s in zip(rows, best_known_scores(rows))])
        beaten = {
            e: len(
                {r["theta_index"] for r in rows if r["env"] == e and float(r["utility"]) > float(r["v_max"])}
            )
            for e in envs
        }
        t3 += [
            "",
            "## The same runs scored with best-known bounds",
            "",
            "v_max (v_min) raised (lowered) to the best (worst) utility any run reached for that true",
            "preference, so no run is clipped; true preferences whose reference v_max a run beat: "
            + ", ".join(f"{e} {beaten[e]}" for e in envs)
            + ".",
            "",
        ]
    t3 += ["| method | " + " | ".join(f"{e}, β = 10" for e in envs) + " |", "|---|" + "---|" * len(envs)]
    for method in ("PASTEL", "RDPS", "VIPER") + ABLATIONS[1:]:
        if any((e, method, "beta10") in other for e in envs):
            t3.append(
                f"| {method} | " + " | ".join(mean_se(other.get((e, method, "beta10"))) for e in envs) + " |"
            )
    return {
        "table2.md": "\n".join(t2),
        "table3.md": "\n".join(t3) + "\n",
        "curves.md": curves_table(rows),
    }


_STRONGEST_NOTE = (
    "Scored with the strongest known bounds (`pastel_lite/data/references/strongest-<env>.json`, "
    "`make references`); the sweep's reference bounds, which some runs beat, are beside them."
)


def queries_to_match(
    rows: Sequence[dict], env_id: str, method: str, other: str = "RDPS", regime: str = "beta10"
) -> tuple[float | None, int, int]:
    """Return `(median, never, n)` of the first query from which a run of `method` stays >= its pair's score.

    A run's pair is the run of `other` with the same true preference and seed, and its score is
    the one `other` ends with after all its queries. Over the `n` paired runs: the median of that
    query (1-based; a run that never gets there counts as later than any, so the median is None
    when half or more never do) and `never`, how many do not within their T queries. Both curves
    of a pair have the same bounds: the rescored ones if both rows are `rescored`, else the
    curves as written.
    """
    pairs: dict[tuple[str, str], dict[str, dict]] = {}
    for r in rows:
        if r["env"] == env_id and r["regime"] == regime and r["method"] in (method, other):
            pairs.setdefault((r["theta_index"], r["seed"]), {})[r["method"]] = r
    reached = []
    for pair in pairs.values():
        if method in pair and other in pair:
            column = "curve" if all("curve_sweep" in r for r in pair.values()) else "curve_sweep"
            run, end = (np.array(json.loads(pair[m].get(column, pair[m]["curve"]))) for m in (method, other))
            reached.append(queries_to_reach(run, float(end[-1])))
    if not reached:
        return None, 0, 0
    median = float(np.median([np.inf if q is None else q for q in reached]))
    return (median if np.isfinite(median) else None), sum(q is None for q in reached), len(reached)


def curves_table(rows: Sequence[dict]) -> str:
    """Return the Markdown of the query-efficiency table (β = 10) of `rows`.

    For `rescored` rows the curves are scored with the rows' bounds (the strongest known), and a
    last column gives the queries to 0.95 with the sweep's reference bounds the runs were written with;
    a method whose rows cannot be rescored (no `curve_utility`) is then named below the table instead.
    """
    rows = unique_rows(rows)
    strongest = any("curve_sweep" in r for r in rows)
    out = [
        "# Query efficiency (β = 10): mean score of the current recommendation, the first query from",
        "which the mean stays >= 0.95, and per run the first query from which it stays >= the score",
        "the RDPS run with the same θ and seed ends with after all T queries (median over the runs;",
        "how many never do within T",
        "",
        "| env | method | after 1 query | after T/2 | after T | queries to 0.95 | queries to RDPS's final |",
        "|---|---|---|---|---|---|---|",
    ]
    out[3] += ")"
    if strongest:
        out[3] += ", scored with the strongest known bounds; the last column scores the same curves"
        out.insert(4, "with the sweep's reference bounds")
        out[6] += " queries to 0.95, sweep bounds |"
        out[7] += "---|"
    never = lambda q, c: str(q) if q is not None else f"not within {len(c)}"  # noqa: E731
    unscored = []
    for (env_id, method, regime), s in sorted(summarize(rows).items()):
        if regime != "beta10" or s["curve"] is None or method == "VIPER":
            continue
        if strongest and not s["curve_rescored"]:  # its curves have the sweep's bounds: not comparable
            unscored.append(f"{env_id} {method}")
            continue
        c = s["curve"]
        rdps = "–"
        if method != "RDPS":
            median, never_n, n = queries_to_match(rows, env_id, method)
            if n:
                rdps = f"{median:g}" if median is not None else f"not within {len(c)}"
                rdps += f" ({never_n} of {n} never)"
        line = (
            f"| {env_id} | {method} | {c[0]:.3f} | {c[len(c) // 2 - 1]:.3f} | {c[-1]:.3f} | "
            f"{never(queries_to_reach(c), c)} | {rdps} |"
        )
        sweep = f" {never(queries_to_reach(s['curve_sweep']), c)} |" if strongest else ""
        out.append(line + sweep)
    if unscored:
        lacking = ", ".join(unscored)
        out += ["", f"Not shown, their rows lack each query's utility (`curve_utility`): {lacking}"]
    return "\n".join(out) + "\n"


def paired_runs(rows: Sequence[dict], env_id: str, a: tuple[str, str], b: tuple[str, str]) -> np.ndarray:
    """Return scores of runs `a` minus `b` (each `(method, regime)`) over the (theta, seed) both have."""
    score = {
        (r["method"], r["regime"], r["theta_index"], r["seed"]): float(r["score"])
        for r in rows
        if r["env"] == env_id
    }
    return np.array(
        [v - score[(*b, t, s)] for (m, g, t, s), v in score.items() if (m, g) == a and (*b, t, s) in score]
    )
