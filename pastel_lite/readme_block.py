"""The README's results block: a table and paragraphs whose every number is computed from runs.csv.

`python -m pastel_lite.report readme [--check]` rewrites (or checks) the text between the
README's markers `README_START` and `README_END` with `readme_results(runs_csv)`.
"""

from __future__ import annotations

import csv
import json
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.experiment_grid import ABLATIONS, METHODS, PEOPLE, own_scored
from pastel_lite.people_table import people_table
from pastel_lite.rescoring import rescored
from pastel_lite.tables import PAPER, best_known_scores, mean_se, paired_runs, queries_to_reach, summarize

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
    diffs = paired_runs(rows, env_id, (method, regime), (other, regime))
    if len(diffs) < 2:
        raise ValueError(f"{env_id}: need >= 2 runs of both {method} and {other} to pair, got {len(diffs)}")
    return float(diffs.mean()), float(diffs.std(ddof=1) / np.sqrt(len(diffs))), len(diffs)


def _paragraph(text: str) -> str:
    return textwrap.fill(text, width=100, break_long_words=False, break_on_hyphens=False)


def _readme_table(stats: dict) -> list[str]:
    """The results table: ours beside the paper's, per method and env (β = 10)."""
    out = ["| method | ours PotholeWorld | paper | ours CartPole | paper |", "|---|---|---|---|---|"]
    for method in _TRIO + ABLATIONS[1:]:
        cells = []
        for env_id in (POTHOLE, CARTPOLE):
            ours = mean_se(stats.get((env_id, method, "beta10")))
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
    grid = (
        f"{n_theta} true preferences × {n_seed} seeds, β = 10, T = {T[POTHOLE]} (PotholeWorld) / "
        f"{T[CARTPOLE]} (CartPole); every chosen tree scored by {scoring}"
    )
    results = (
        "results in `pastel_lite/data/results/` (one CSV row per run, the tables, `figure2.png`, "
        f"`curves.png`). {sum(int(r['clipped']) for r in rows):,} of {len(rows):,} runs"
    )
    strongest = any("score_sweep" in r for r in rows)
    if strongest:
        intro = (
            f"{grid} and normalised with the strongest known bounds (`make references`: a long search per "
            f"θ from every known tree, `pastel_lite/data/references/strongest-<env>.json`); {results} are "
            f"clipped to [0, 1]. "
            + (
                "The learning curves (`curves.md`, `curves.png`, the queries to 0.95 below) are scored "
                "with them too."
                if all("curve_sweep" in r for r in main)
                else "The learning curves (`curves.md`, the queries to 0.95 below) are still scored with "
                "the sweep's reference bounds: some rows lack each query's utility (`curve_utility`)."
            )
        )
    else:
        clipped = {e: s(e, "PASTEL")["clipped"] for e in envs}
        intro = (
            f"{grid}; {results} were clipped to [0, 1] (a run found a tree better than the reference EAs' "
            f"best for θ; such a run counts as 1); PASTEL's clipped runs: {clipped[CARTPOLE]} on CartPole, "
            f"{clipped[POTHOLE]} on PotholeWorld. `table3.md` also scores every run with best-known "
            f"bounds (below the table)."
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
    if strongest:
        k = lambda e, m: s(e, m)["mean_sweep"]  # noqa: E731
        swept = {
            e: len(
                {
                    r["theta_index"]
                    for r in main
                    if r["env"] == e and float(r["utility"]) > float(r.get("v_max_sweep", r["v_max"]))
                }
            )
            for e in envs
        }
        facts.append(
            f"With the sweep's reference bounds (4 EAs of 32 trees, 30 generations per θ), which some run "
            f"beat on {swept[CARTPOLE]} of CartPole's {n_theta} θ and {swept[POTHOLE]} of PotholeWorld's, "
            f"the same runs scored PASTEL {k(CARTPOLE, 'PASTEL'):.4f} on CartPole and "
            f"{k(POTHOLE, 'PASTEL'):.4f} on PotholeWorld, RDPS {k(CARTPOLE, 'RDPS'):.4f} / "
            f"{k(POTHOLE, 'RDPS'):.4f}, VIPER {k(CARTPOLE, 'VIPER'):.4f} / {k(POTHOLE, 'VIPER'):.4f} "
            f"(`table3.md`, below the table)."
        )
    else:
        facts.append(
            f"With best-known bounds (v_max raised to the best utility any of the {len(rows):,} runs "
            f"reached for that θ, v_min lowered likewise; `table3.md`), PASTEL scores "
            f"{mean_se(known[(CARTPOLE, 'PASTEL', 'beta10')])} on CartPole and "
            f"{mean_se(known[(POTHOLE, 'PASTEL', 'beta10')])} on PotholeWorld, RDPS "
            f"{k(CARTPOLE, 'RDPS'):.4f} / {k(POTHOLE, 'RDPS'):.4f}, VIPER {k(CARTPOLE, 'VIPER'):.4f} / "
            f"{k(POTHOLE, 'VIPER'):.4f}. Some run beat the reference v_max on {beaten[CARTPOLE]} of "
            f"CartPole's {n_theta} θ and "
            f"{beaten[POTHOLE]} of PotholeWorld's."
        )
    other_bounds = "the sweep's reference bounds" if strongest else "best-known bounds"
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
        f"**{mean_se(cart)}** (paper {PAPER[('table3', CARTPOLE)]['PASTEL'].split(' ±')[0]}). "
        f"CartPole's distance to the target is {'smaller' if close else 'larger'} than its standard "
        f"error, and with {other_bounds} CartPole is {k(CARTPOLE, 'PASTEL'):.4f}. "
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


def _people_fact(rows: Sequence[dict]) -> str:
    """The paragraph before the people table: where the runs are and what each person is."""
    people = [r for r in rows if r["regime"] in PEOPLE]
    per = {
        e: len({(r["theta_index"], r["seed"]) for r in people if r["env"] == e}) for e in (POTHOLE, CARTPOLE)
    }
    forget = any(r["method"] == "PASTEL-FORGET" for r in rows)
    direction = any(r["method"] == "PASTEL-INFO" for r in rows)
    library = any(r["method"] in ("PASTEL-LIB", "PASTEL-NOLIB") for r in rows)
    own = any(own_scored(r["regime"]) for r in rows)
    ordinal = iter(("second", "third", "fourth", "fifth"))
    own_table = next(ordinal) if own else ""
    forget_table = next(ordinal) if forget else ""
    direction_table = next(ordinal) if direction else ""
    library_table = next(ordinal) if library else ""
    return (
        f"People who are not Bradley–Terry (`make people`, rows of `runs.csv` whose regime is a person; "
        f"{per[POTHOLE]} (θ, seed) pairs on PotholeWorld, {per[CARTPOLE]} on CartPole; "
        f"`pastel_lite/data/results/people.md`)."
        + (
            " The two the features cannot describe, a hidden taste and a satisficer, have no bounds "
            "under θ, so they are scored by their own utility (`pastel_lite.person_scores`: the "
            "satisficer among the known trees, the hidden taste between its own strongest bounds): "
            f"the {own_table} table."
            if own
            else ""
        )
        + (
            " Of the four scored under θ, the drifting person costs PASTEL most (the first table's last "
            "column), so `make people` also runs PASTEL-FORGET, which counts older answers less "
            f"(`PastelConfig(forget={METHODS['PASTEL-FORGET']['forget']:g})`), under it and at β = 10: "
            f"the {forget_table} table."
            if forget
            else ""
        )
        + (
            " PASTEL asks the pair whose answer tells most about θ's direction alone, the part that "
            "ranks trees, averaging over the person's consistency; `make people` also runs PASTEL-INFO, "
            'which asks about θ itself (`PastelConfig(selection="information")`), beside PASTEL at '
            f"β = 10 and, on PotholeWorld, at ε = 0.25: the {direction_table} table. What the "
            "direction rule does to the drifting person's posterior is measured in docs/DECISIONS.md "
            '("Asking about the direction by default", `scripts/drift_posterior.py`).'
            if direction
            else ""
        )
        + (
            " PASTEL starts from Π0 and a library of trees that EAs grew offline for random "
            "preference directions on CartPole, and from Π0 alone on PotholeWorld (`PastelConfig.library`, "
            "`pastel_lite.library`, `make libraries`); `make people` runs the other choice on each env, "
            "PASTEL-NOLIB on CartPole and PASTEL-LIB on PotholeWorld, at β = 10 and, on PotholeWorld, "
            f'at ε = 0.25: the {library_table} table (docs/DECISIONS.md, "A library of trees for '
            'random preferences").'
            if library
            else ""
        )
    )


def score_episodes_of(results: str | Path) -> int | None:
    """The scoring episodes the `config.json` in folder `results` records (None without one)."""
    config = Path(results) / "config.json"
    return json.loads(config.read_text()).get("score_episodes") if config.exists() else None


def readme_results(runs_csv: str | Path, strongest: dict | None = None) -> str:
    """Return the README's results block (Markdown, between the markers) computed from a results CSV.

    Needs the β = 10 runs of PASTEL, RDPS and VIPER on both envs (and, as the full reproduction has
    them, the ablations and PotholeWorld's noise regimes); the scoring episodes come from the
    `config.json` beside the CSV when there is one. With `strongest` (`load_strongest()`), final
    scores use the strongest known bounds and the sweep's are reported beside them.
    """
    path = Path(runs_csv)
    if not path.exists():
        raise ValueError(f"no results CSV at {path}; run `python -m pastel_lite.experiments all` first")
    with path.open(newline="") as handle:
        every = rescored(list(csv.DictReader(handle)), strongest or {})
    rows = [r for r in every if r["regime"] not in PEOPLE]  # the people have a table of their own
    stats = summarize(rows)
    missing = [f"{e} {m}" for e in (POTHOLE, CARTPOLE) for m in _TRIO if (e, m, "beta10") not in stats]
    if missing:
        raise ValueError(f"{path} lacks the beta = 10 runs of {', '.join(missing)}")
    episodes = score_episodes_of(path.parent)
    intro, *facts = _readme_facts(rows, stats, episodes)
    blocks = [_paragraph(intro), "\n".join(_readme_table(stats)), *(_paragraph(f) for f in facts)]
    if len(every) > len(rows):
        blocks += [_paragraph(_people_fact(every)), people_table(every).split("\n", 1)[1].strip("\n")]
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
