"""The experiments' report (docs/DESIGN.md, "Experiments and the metric"): tables beside the paper's, plots.

Pure functions of the results CSV's rows (`experiments.read_rows`), so the tables can be rebuilt
from the shipped `pastel_lite/data/results/runs.csv` without rerunning anything; only
`write_report` touches matplotlib.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pastel_lite.envs import CARTPOLE, ENV_IDS, POTHOLE

if TYPE_CHECKING:
    from pastel_lite.experiments import ExperimentConfig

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

ABLATIONS = ("PASTEL", "PASTEL-DTEA", "PASTEL-ITER", "PASTEL-PFF", "PASTEL-CSS", "PASTEL-EQ7", "PASTEL-EQ8")
"""The rows of Table 3, in order (their flags: `experiments.METHODS`)."""

REGIME_LABELS = {
    "beta10": 'β = 10 (paper: "easy")',
    "eps0.05": "ε = 0.05",
    "eps0.25": 'ε = 0.25 (paper: "medium")',
}
"""Regime name (`experiments.REGIMES`, same keys and order) -> its row label in Table 2."""


KEY_COLUMNS = ("env", "method", "regime", "theta_index", "seed")
"""The columns that identify a run: a results file holds each key once."""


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

    Each run counts once (`unique_rows`).
    """
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for row in unique_rows(rows):
        groups.setdefault((row["env"], row["method"], row["regime"]), []).append(row)
    out = {}
    for key, group in groups.items():
        scores = np.array([float(r["score"]) for r in group])
        curves = [json.loads(r["curve"]) for r in group]
        cosines = [json.loads(r["cosine"]) for r in group if r["cosine"] != "[]"]
        same = lambda xs: len({len(x) for x in xs}) == 1  # noqa: E731
        out[key] = dict(
            mean=float(scores.mean()),
            n=len(scores),
            se=float(scores.std(ddof=1) / np.sqrt(len(scores))) if len(scores) > 1 else float("nan"),
            clipped=sum(int(r["clipped"]) for r in group),
            curve=np.mean(curves, axis=0) if same(curves) else None,
            cosine=np.mean(cosines, axis=0) if cosines and same(cosines) else None,
        )
    return out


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


def _cell(stats: dict | None) -> str:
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
    stats = summarize(rows)
    envs = [e for e in ENV_IDS if any(k[0] == e for k in stats)]
    t2 = ["# Table 2: mean normalised score ± s.e. by user noise", ""]
    for env_id in envs:
        t2 += [
            f"## {env_id}",
            "",
            "| user noise | PASTEL | RDPS | VIPER | runs (clipped) "
            "| paper PASTEL | paper RDPS | paper VIPER |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for regime in REGIME_LABELS:
            cells = [stats.get((env_id, m, regime)) for m in ("PASTEL", "RDPS", "VIPER")]
            if not any(cells):
                continue
            paper = PAPER.get(("table2", env_id, regime), {})
            runs = "/".join(f"{c['n']} ({c['clipped']})" for c in cells if c)
            t2.append(
                f"| {REGIME_LABELS[regime]} | "
                + " | ".join(_cell(c) for c in cells)
                + f" | {runs} | "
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
                f"{_cell(stats.get((e, method, 'beta10')))} | {PAPER.get(('table3', e), {}).get(method, '–')}"
                for e in envs
            )
            + " |"
        )
    known = summarize([dict(r, score=s) for r, s in zip(rows, best_known_scores(rows))])
    beaten = {
        e: len({r["theta_index"] for r in rows if r["env"] == e and float(r["utility"]) > float(r["v_max"])})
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
        "| method | " + " | ".join(f"{e}, β = 10" for e in envs) + " |",
        "|---|" + "---|" * len(envs),
    ]
    for method in ("PASTEL", "RDPS", "VIPER") + ABLATIONS[1:]:
        if any((e, method, "beta10") in known for e in envs):
            t3.append(
                f"| {method} | " + " | ".join(_cell(known.get((e, method, "beta10"))) for e in envs) + " |"
            )
    eff = [
        "# Query efficiency (β = 10): mean score of the current recommendation, and the first query",
        "from which it stays >= 0.95, or >= the score RDPS ends with after all T queries",
        "",
        "| env | method | after 1 query | after T/2 | after T | queries to 0.95 | queries to RDPS's final |",
        "|---|---|---|---|---|---|---|",
    ]
    for (env_id, method, regime), s in sorted(stats.items()):
        if regime == "beta10" and s["curve"] is not None and method != "VIPER":
            c, rdps_stats = s["curve"], stats.get((env_id, "RDPS", regime))
            reach = [
                queries_to_reach(c, level)
                for level in (0.95, rdps_stats["mean"] if rdps_stats and method != "RDPS" else np.inf)
            ]
            eff.append(
                f"| {env_id} | {method} | {c[0]:.3f} | {c[len(c) // 2 - 1]:.3f} | {c[-1]:.3f} | "
                + " | ".join(f"{r}" if r is not None else f"not within {len(c)}" for r in reach[:1])
                + (" | – |" if method == "RDPS" else f" | {reach[1] or f'not within {len(c)}'} |")
            )
    return {"table2.md": "\n".join(t2), "table3.md": "\n".join(t3) + "\n", "curves.md": "\n".join(eff) + "\n"}


_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read the process's umask (the only way is to set it), then put it back


def write_atomic(path: Path, data: str | bytes) -> None:
    """Replace `path` by `data` atomically: a temporary file beside it, fsync, `os.replace`, fsync the folder.

    A kill or a full disk leaves the old file or the new one, never a torn or empty one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_UMASK
        os.chmod(tmp, mode)  # mkstemp makes 0600; keep the mode a plain write would give
        with os.fdopen(fd, "wb") as handle:
            handle.write(data.encode("utf-8") if isinstance(data, str) else data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if hasattr(os, "O_DIRECTORY"):  # make the rename itself durable (POSIX)
        folder = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)


def write_report(rows: Sequence[dict], out: Path, config: ExperimentConfig | None = None) -> list[Path]:
    """Write the Markdown tables, Figure 2 and the learning curves of `rows` into `out`, each atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rows = unique_rows(rows)
    written = []
    for name, text in markdown_tables(rows).items():
        write_atomic(out / name, text)
        written.append(out / name)
    if config is not None:
        settings = json.dumps(dataclasses.asdict(config), indent=1, default=str) + "\n"
        write_atomic(out / "config.json", settings)
    stats = summarize(rows)
    envs = [e for e in ENV_IDS if any(k[0] == e for k in stats)]
    if not envs:
        return written
    fig, axes = plt.subplots(len(envs), 1, figsize=(11, 3.2 * len(envs)), squeeze=False)
    for ax, env_id in zip(axes[:, 0], envs):
        for shift, method in ((-0.2, "PASTEL"), (0.2, "VIPER")):
            by_theta: dict[int, list[float]] = {}
            for r in rows:
                if (r["env"], r["method"], r["regime"]) == (env_id, method, "beta10"):
                    by_theta.setdefault(int(r["theta_index"]), []).append(float(r["score"]))
            if by_theta:
                idx = np.array(sorted(by_theta))
                ax.bar(idx + shift, [np.mean(by_theta[i]) for i in idx], width=0.4, label=method)
        ax.set(
            title=f"{env_id}: normalised score per true preference (β = 10)",
            xlabel="true preference index",
            ylabel="score",
            ylim=(0, 1.05),
        )
        ax.legend(loc="lower right")
    fig.tight_layout()
    _save_figure(fig, out / "figure2.png")
    plt.close(fig)
    fig, axes = plt.subplots(2, len(envs), figsize=(6 * len(envs), 7), squeeze=False)
    for col, env_id in enumerate(envs):
        for (e, method, regime), s in sorted(stats.items()):
            if e != env_id or regime != "beta10" or s["curve"] is None:
                continue
            c = s["curve"]
            if method == "VIPER":
                axes[0, col].axhline(c[0], color="gray", ls="--", label="VIPER")
            else:
                axes[0, col].plot(np.arange(1, len(c) + 1), c, label=method)
            if s["cosine"] is not None:
                axes[1, col].plot(np.arange(1, len(s["cosine"]) + 1), s["cosine"], label=method)
        axes[0, col].set(
            title=f"{env_id}: score of the current recommendation", xlabel="query", ylabel="mean score"
        )
        axes[1, col].set(title="mean cosine(estimate, true θ)", xlabel="query", ylabel="cosine")
        axes[0, col].legend(fontsize=7)
        axes[1, col].legend(fontsize=7)
    fig.tight_layout()
    _save_figure(fig, out / "curves.png")
    plt.close(fig)
    return written + [out / "figure2.png", out / "curves.png"]


def _save_figure(fig: object, path: Path) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)  # type: ignore[attr-defined]
    write_atomic(path, buffer.getvalue())


# --- the README's results block ----------------------------------------------------------------

README_START, README_END = "<!-- results:start -->", "<!-- results:end -->"
"""The markers around the README's generated results block (`python -m pastel_lite.report readme`)."""
TARGET = 0.98
"""The project's target for PASTEL's mean normalised score on both envs."""
_TRIO = ("PASTEL", "RDPS", "VIPER")
_LABELS = {
    "PASTEL-EQ7": "PASTEL-EQ7 (the paper's Eq. 7 and vote)",
    "PASTEL-EQ8": "PASTEL-EQ8 (the paper's elicitation as written)",
}
_SHORT = {POTHOLE: "PotholeWorld", CARTPOLE: "CartPole"}


def theta_means(rows: Sequence[dict], env_id: str, method: str, regime: str = "beta10") -> dict[str, float]:
    """Return `{theta: mean score over its seeds}` of one method's rows (`theta` spelt as in the CSV)."""
    by_theta: dict[str, list[float]] = {}
    for r in rows:
        if (r["env"], r["method"], r["regime"]) == (env_id, method, regime):
            by_theta.setdefault(r["theta"], []).append(float(r["score"]))
    return {theta: float(np.mean(scores)) for theta, scores in by_theta.items()}


def paired_difference(
    rows: Sequence[dict], env_id: str, method: str, other: str, regime: str = "beta10"
) -> tuple[float, float, int]:
    """Return `(mean, s.e., n)` of `method`'s score minus `other`'s over the runs (theta, seed) both have."""
    score = {
        (r["method"], r["theta_index"], r["seed"]): float(r["score"])
        for r in rows
        if (r["env"], r["regime"]) == (env_id, regime) and r["method"] in (method, other)
    }
    diffs = np.array(
        [
            v - score[(other, t, seed)]
            for (m, t, seed), v in score.items()
            if m == method and (other, t, seed) in score
        ]
    )
    if len(diffs) < 2:
        raise ValueError(f"{env_id}: need >= 2 runs of both {method} and {other} to pair, got {len(diffs)}")
    return float(diffs.mean()), float(diffs.std(ddof=1) / np.sqrt(len(diffs))), len(diffs)


def _paragraph(text: str) -> str:
    import textwrap

    return textwrap.fill(text, width=100, break_long_words=False, break_on_hyphens=False)


def _readme_table(stats: dict) -> list[str]:
    """The results table: ours beside the paper's, per method and env (β = 10)."""
    out = ["| method | ours PotholeWorld | paper | ours CartPole | paper |", "|---|---|---|---|---|"]
    for method in _TRIO + ABLATIONS[1:]:
        cells = []
        for env_id in (POTHOLE, CARTPOLE):
            ours = _cell(stats.get((env_id, method, "beta10")))
            paper = PAPER.get(("table3", env_id), {}).get(method)
            cells += [
                f"**{ours}**" if method == "PASTEL" else ours,
                paper or PAPER.get(("table2", env_id, "beta10"), {}).get(method, "–"),
            ]
        if cells[0] != "–" or cells[2] != "–":
            out.append(f"| {_LABELS.get(method, method)} | " + " | ".join(cells) + " |")
    return out


def _readme_facts(rows: Sequence[dict], stats: dict, episodes: int | None) -> list[str]:
    """The paragraphs around the table, every number computed from `rows`."""
    s = lambda e, m, regime="beta10": stats.get((e, m, regime))  # noqa: E731
    envs, main = (POTHOLE, CARTPOLE), [r for r in rows if r["regime"] == "beta10"]
    n_theta, n_seed = len({r["theta_index"] for r in main}), len({r["seed"] for r in main})
    T = {e: max(int(r["queries"]) for r in main if (r["env"], r["method"]) == (e, "PASTEL")) for e in envs}
    scoring = f"one fixed {episodes}-episode evaluation" if episodes else "one fixed evaluation"
    clipped = {e: s(e, "PASTEL")["clipped"] for e in envs}
    intro = (
        f"{n_theta} true preferences × {n_seed} seeds, β = 10, T = {T[POTHOLE]} (PotholeWorld) / "
        f"{T[CARTPOLE]} (CartPole); every chosen tree scored by {scoring}; results in "
        f"`pastel_lite/data/results/` (one CSV row per run, the tables, `figure2.png`, `curves.png`). "
        f"{sum(int(r['clipped']) for r in rows):,} of {len(rows):,} runs were clipped to [0, 1] (a run "
        f"found a tree better than the reference EAs' best for θ; such a run counts as 1); PASTEL's "
        f"clipped runs: {clipped[CARTPOLE]} on CartPole, {clipped[POTHOLE]} on PotholeWorld. "
        f"`table3.md` also scores every run with best-known bounds (below the table)."
    )
    facts = []
    noisy = [g for g in ("eps0.05", "eps0.25") if all(s(POTHOLE, m, g) for m in _TRIO)]
    if noisy:
        trio = {g: " / ".join(f"{s(POTHOLE, m, g)['mean']:.4f}" for m in _TRIO) for g in noisy}
        label = {"eps0.05": "ε = 0.05", "eps0.25": 'ε = 0.25 ("medium")'}
        paper = " / ".join(PAPER[("table2", POTHOLE, "eps0.25")][m].split(" ±")[0] for m in _TRIO)
        facts.append(
            "User noise on PotholeWorld (Table 2), PASTEL / RDPS / VIPER: "
            + "; ".join(f"{label[g]}: {trio[g]}" for g in noisy)
            + f" (paper, medium: {paper})."
        )
    known = summarize([dict(r, score=k) for r, k in zip(rows, best_known_scores(rows))])
    k = lambda e, m: known[(e, m, "beta10")]["mean"]  # noqa: E731
    beaten = {
        e: len({r["theta_index"] for r in main if r["env"] == e and float(r["utility"]) > float(r["v_max"])})
        for e in envs
    }
    facts.append(
        f"With best-known bounds (v_max raised to the best utility any of the {len(rows):,} runs "
        f"reached for that θ, v_min lowered likewise; `table3.md`), PASTEL scores "
        f"{_cell(known[(CARTPOLE, 'PASTEL', 'beta10')])} on CartPole and "
        f"{_cell(known[(POTHOLE, 'PASTEL', 'beta10')])} on PotholeWorld, RDPS "
        f"{k(CARTPOLE, 'RDPS'):.4f} / {k(POTHOLE, 'RDPS'):.4f}, VIPER {k(CARTPOLE, 'VIPER'):.4f} / "
        f"{k(POTHOLE, 'VIPER'):.4f}. Some run beat the reference v_max on {beaten[CARTPOLE]} of "
        f"CartPole's {n_theta} θ and "
        f"{beaten[POTHOLE]} of PotholeWorld's."
    )
    orders = {e: " > ".join(sorted(_TRIO, key=lambda m: -s(e, m)["mean"])) for e in envs}
    order = (
        f"{orders[POTHOLE]} on both envs"
        if orders[POTHOLE] == orders[CARTPOLE]
        else f"{orders[POTHOLE]} on PotholeWorld and {orders[CARTPOLE]} on CartPole"
    )
    met = [_SHORT[e] for e in envs if s(e, "PASTEL")["mean"] >= TARGET]
    verdict = {2: "meets the ≥ 0.98 target on both", 0: "misses the ≥ 0.98 target on both"}.get(
        len(met), f"meets the ≥ 0.98 target on {''.join(met)} only"
    )
    cart, means = s(CARTPOLE, "PASTEL"), theta_means(rows, CARTPOLE, "PASTEL")
    worst, close = min(means, key=means.get), abs(cart["mean"] - TARGET) < cart["se"]
    facts.append(
        f"{order}, and PASTEL {verdict}: PotholeWorld {s(POTHOLE, 'PASTEL')['mean']:.4f}, CartPole "
        f"**{_cell(cart)}** (paper {PAPER[('table3', CARTPOLE)]['PASTEL'].split(' ±')[0]}). "
        f"CartPole's distance to the target is {'smaller' if close else 'larger'} than its standard "
        f"error, and with best-known bounds CartPole is {k(CARTPOLE, 'PASTEL'):.4f}. "
        f"{sum(v < 0.95 for v in means.values())} of CartPole's {len(means)} θ average below 0.95 "
        f"over their seeds; the worst is θ = ({worst.replace(',', ', ')}) at {means[worst]:.3f}."
    )
    reach = []
    for e in envs:
        curves = {
            m: s(e, m)["curve"]
            for m in ("PASTEL", "PASTEL-EQ7", "PASTEL-CSS", "PASTEL-EQ8", "RDPS")
            if s(e, m) and s(e, m)["curve"] is not None
        }
        steps = {m: queries_to_reach(c) for m, c in curves.items()}
        reach.append(
            f"{_SHORT[e]} "
            + ", ".join(f"{m} {q}" if q else f"{m} never within {len(curves[m])}" for m, q in steps.items())
        )
    facts.append(
        "Queries until the mean score stays ≥ 0.95 (from the learning curves, "
        "`pastel_lite/data/results/curves.md`): " + "; ".join(reach) + "."
    )
    cosine = [
        f"{_SHORT[e]} "
        + ", ".join(
            f"{m} {s(e, m)['cosine'][-1]:.3f}"
            for m in ABLATIONS
            if m in ("PASTEL", "PASTEL-EQ7", "PASTEL-EQ8") and s(e, m)
        )
        for e in (CARTPOLE, POTHOLE)
    ]
    facts.append("The estimates' mean cosine to θ after the last query: " + "; ".join(cosine) + ".")
    paired = [
        f"{_SHORT[e]} PASTEL − {other} {d:+.4f} ± {se:.4f} ({n} runs)"
        for e in (CARTPOLE, POTHOLE)
        for other in ("PASTEL-EQ7", "PASTEL-EQ8")
        if s(e, other)
        for d, se, n in [paired_difference(rows, e, "PASTEL", other)]
    ]
    facts.append("Paired over the same θ and seeds: " + "; ".join(paired) + ".")
    return [intro, *facts]


def readme_results(runs_csv: str | Path) -> str:
    """Return the README's results block (Markdown, between the markers) computed from a results CSV.

    Needs the β = 10 runs of PASTEL, RDPS and VIPER on both envs (and, as the full reproduction has
    them, the ablations and PotholeWorld's noise regimes); the scoring episodes come from the
    `config.json` beside the CSV when there is one.
    """
    import csv

    path = Path(runs_csv)
    if not path.exists():
        raise ValueError(f"no results CSV at {path}; run `python -m pastel_lite.experiments all` first")
    with path.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    stats = summarize(rows)
    missing = [f"{e} {m}" for e in (POTHOLE, CARTPOLE) for m in _TRIO if (e, m, "beta10") not in stats]
    if missing:
        raise ValueError(f"{path} lacks the beta = 10 runs of {', '.join(missing)}")
    config = path.parent / "config.json"
    episodes = json.loads(config.read_text()).get("score_episodes") if config.exists() else None
    intro, *facts = _readme_facts(rows, stats, episodes)
    blocks = [_paragraph(intro), "\n".join(_readme_table(stats)), *(_paragraph(f) for f in facts)]
    return "\n\n".join(blocks) + "\n"


def replace_results_block(readme: str, block: str) -> str:
    """Return `readme` with the text between `README_START` and `README_END` replaced by `block`."""
    start, end = readme.find(README_START), readme.find(README_END)
    if start < 0 or end < start:
        raise ValueError(
            f"the README needs the markers {README_START} and {README_END} (in that order) "
            "around its results block"
        )
    return readme[: start + len(README_START)] + "\n" + block + readme[end:]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: `python -m pastel_lite.report readme [--csv CSV] [--readme README] [--check]`."""
    import argparse

    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(
        prog="python -m pastel_lite.report",
        description="Regenerate the README's results block from a results CSV.",
    )
    parser.add_argument("command", choices=["readme"])
    parser.add_argument("--csv", type=Path, default=root / "pastel_lite" / "data" / "results" / "runs.csv")
    parser.add_argument("--readme", type=Path, default=root / "README.md")
    parser.add_argument("--check", action="store_true", help="exit 1 if the README's block is out of date")
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    new = replace_results_block(text, readme_results(args.csv))
    if args.check:
        print(f"{args.readme}: results block " + ("up to date" if new == text else "out of date"))
        return int(new != text)
    args.readme.write_text(new)
    print(f"{args.readme}: results block regenerated from {args.csv}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
