"""The people table: PASTEL, PASTEL-EQ7, RDPS and VIPER under simulated people who are not Bradley–Terry.

A pure function of the results rows, like the paper's tables (`tables`); the people are
`experiment_grid.PEOPLE` (`python -m pastel_lite.experiments people`).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

import numpy as np

from pastel_lite.envs import ENV_IDS
from pastel_lite.experiment_grid import METHODS, PEOPLE, PEOPLE_LABELS, REGIME_LABELS, own_scored
from pastel_lite.tables import mean_se, paired_runs, queries_to_reach, summarize, unique_rows

__all__ = ["people_table"]


def _paired(rows: Sequence[dict], env_id: str, a: tuple[str, str], b: tuple[str, str]) -> str:
    """ "mean ± s.e." of run (method, regime) `a` minus `b` over the (theta, seed) both have."""
    diffs = paired_runs(rows, env_id, a, b)
    if len(diffs) < 2:
        return "–"
    return f"{diffs.mean():+.4f} ± {diffs.std(ddof=1) / np.sqrt(len(diffs)):.4f}"


def people_table(rows: Sequence[dict]) -> str:
    """Return the Markdown of the people table: each method under each simulated person (`PEOPLE`)."""
    rows = unique_rows(rows)
    stats = summarize(rows)
    methods = ("PASTEL", "PASTEL-EQ7", "RDPS", "VIPER")
    out = [
        "# Simulated people who are not Bradley–Terry: mean normalised score ± s.e.",
        "",
        "Each person here wraps a β = 10 Bradley–Terry user with the run's θ and is scored under that θ.",
        "The last two columns pair runs over the same θ and seed.",
        "",
        "| env | person | " + " | ".join(methods) + " | runs | PASTEL − RDPS | PASTEL − PASTEL at β = 10 |",
        "|---|---|" + "---|" * (len(methods) + 3),
    ]
    out += _person_lines(rows, stats, methods, [p for p in PEOPLE if not own_scored(p)], rows)
    tables = _own_scored(rows, stats, methods) + _forgetting(rows, stats) + _direction(rows, stats)
    tables += _library(rows, stats)
    return "\n".join(out + tables) + "\n"


def _person_lines(
    rows: Sequence[dict], stats: dict, methods: Sequence[str], people: Sequence[str], last: Sequence[dict]
) -> list[str]:
    """One line per (env, person) with runs: the methods' means, the run counts, PASTEL − RDPS, and
    PASTEL − PASTEL at beta = 10 with PASTEL's scores read from the rows `last`."""
    lines = []
    for env_id in ENV_IDS:
        for person in people:
            cells = [stats.get((env_id, m, person)) for m in methods]
            if not any(cells):
                continue
            lines.append(
                f"| {env_id} | {PEOPLE_LABELS[person]} | "
                + " | ".join(mean_se(c) for c in cells)
                + f" | {'/'.join(str(c['n']) for c in cells if c)} | "
                + _paired(rows, env_id, ("PASTEL", person), ("RDPS", person))
                + " | "
                + _paired(last, env_id, ("PASTEL", person), ("PASTEL", "beta10"))
                + " |"
            )
    return lines


def _own_scored(rows: Sequence[dict], stats: dict, methods: Sequence[str]) -> list[str]:
    """The lines of the table of the people scored by their own utility among the known trees."""
    theta_rows = [  # the own-scored rows with a score under theta (rescored with its bounds); the rest as is
        dict(r, score=r["score_theta"]) if "score_theta" in r else r
        for r in rows
        if "score_theta" in r or not own_scored(r["regime"])
    ]
    lines = _person_lines(rows, stats, methods, list(filter(own_scored, PEOPLE)), theta_rows)
    if not lines:
        return []
    hidden = [r for r in rows if PEOPLE.get(r["regime"], ("",))[0] == "hidden"]
    between = (  # rescored with the hidden taste's strongest bounds (`rescoring.rescored`), or as run
        "the worst and the best of the known trees and of every tree a committed run chose"
        if hidden and all("score_sweep" in r for r in hidden)
        else "the worst and the best known tree"
    )
    n_clipped = sum(int(r["clipped"]) for r in hidden)
    clipped = f" ({n_clipped} of its {len(hidden)} runs clipped)" if hidden else ""
    return [
        "",
        "## People the features cannot describe: scored by their own utility",
        "",
        *textwrap.wrap(
            "The hidden taste's utility is θ · f plus 0.5 × something the four features lack "
            "(CartPole: how close the cart stays to the centre; PotholeWorld: the share of the road "
            f"driven in the middle lane), normalised between {between}{clipped}. The satisficer's "
            "score is the share of known trees its rule ranks below the chosen one (ties count half). "
            "Known trees: every tree the strongest-bounds search kept, Π0 and the corner trees "
            "(`person_scores`). The last column is the chosen tree's score under θ alone minus "
            "PASTEL's at β = 10, paired over θ and seed: how far the person pulled PASTEL from θ's best.",
            width=100,
            break_on_hyphens=False,
        ),
        "",
        "| env | person | "
        + " | ".join(methods)
        + " | runs | PASTEL − RDPS | PASTEL under θ − PASTEL at β = 10 |",
        "|---|---|" + "---|" * (len(methods) + 3),
        *lines,
    ]


def _beside_pastel(
    rows: Sequence[dict], stats: dict, method: str, regimes: Sequence[tuple[str, str]], reach: bool = False
) -> list[str]:
    """One line per (env, regime) where both `method` and PASTEL have runs (`_beside`)."""
    return _beside(rows, stats, [(method, "PASTEL")], regimes, reach)


def _beside(
    rows: Sequence[dict],
    stats: dict,
    pairs: Sequence[tuple[str, str]],
    regimes: Sequence[tuple[str, str]],
    reach: bool = False,
    named: bool = False,
) -> list[str]:
    """One line per (env, regime, pair (a, b) of `pairs`) where both methods have runs: their means,
    the run count and a − b paired over theta and seed, labelled by `regimes` (regime, label); with
    `reach`, also each one's queries until its mean curve stays >= 0.95; with `named`, a column "a / b"."""
    lines = []
    for env_id in ENV_IDS:
        for regime, label in regimes:
            for a, b in pairs:
                cells = [stats.get((env_id, m, regime)) for m in (a, b)]
                if not all(cells):
                    continue
                gain = _paired(rows, env_id, (a, regime), (b, regime))
                means = " | ".join(mean_se(c) for c in cells)
                line = f"| {env_id} | {label} | " + (f"{a} / {b} | " if named else "")
                line += f"{means} | {cells[0]['n']} | {gain} |"
                if reach:
                    line += " " + " / ".join(str(queries_to_reach(c["curve"]) or "–") for c in cells) + " |"
                lines.append(line)
    return lines


def _forgetting(rows: Sequence[dict], stats: dict) -> list[str]:
    """The lines of the forgetting table: PASTEL-FORGET beside PASTEL at beta = 10 and under drift."""
    regimes = (("beta10", "Bradley–Terry, β = 10"), ("drift", PEOPLE_LABELS["drift"]))
    lines = _beside_pastel(rows, stats, "PASTEL-FORGET", regimes)
    if not lines:
        return []
    return [
        "",
        f"## Forgetting old answers: PASTEL-FORGET (γ = {METHODS['PASTEL-FORGET']['forget']:g})",
        "",
        "PASTEL-FORGET counts the answer given k queries ago γ^k times, in the estimates' fit and in",
        "the posterior (`PastelConfig.forget`). The last column pairs runs over the same θ and seed.",
        "",
        "| env | person | PASTEL-FORGET | PASTEL | runs | PASTEL-FORGET − PASTEL |",
        "|---|---|---|---|---|---|",
        *lines,
    ]


def _beside_pastel_table(
    rows: Sequence[dict], stats: dict, method: str, title: str, prose: Sequence[str]
) -> list[str]:
    """The lines of a table of `method` beside PASTEL with Bradley–Terry users at beta = 10 and, on
    PotholeWorld, at eps = 0.25, with the queries until each mean curve stays >= 0.95; `prose`
    are the lines between the `title` and the table (it says who the users are)."""
    regimes = [(r, REGIME_LABELS[r]) for r in ("beta10", "eps0.25")]
    lines = _beside_pastel(rows, stats, method, regimes, reach=True)
    if not lines:
        return []
    short = method.removeprefix("PASTEL-")
    return [
        "",
        f"## {title}",
        "",
        *prose,
        "",
        f"| env | user | {method} | PASTEL | runs | {method} − PASTEL | queries to 0.95 ({short} / PASTEL) |",
        "|---|---|---|---|---|---|---|",
        *lines,
    ]


def _direction(rows: Sequence[dict], stats: dict) -> list[str]:
    """The direction table: PASTEL-INFO beside PASTEL (`_beside_pastel_table`)."""
    prose = [
        "PASTEL asks the pair whose answer tells most about θ's direction, the part that ranks trees,",
        'with the person\'s consistency averaged (`selection="direction"`, the default); PASTEL-INFO',
        'the pair whose answer tells most about θ itself (`PastelConfig(selection="information")`).',
        "Bradley–Terry users, paired over the same θ and seed.",
    ]
    return _beside_pastel_table(
        rows, stats, "PASTEL-INFO", "Asking about θ or about its direction: PASTEL-INFO", prose
    )


def _library(rows: Sequence[dict], stats: dict) -> list[str]:
    """The library table: runs that start with the env's library beside runs that start from Π0 alone.

    PASTEL's own default differs by env (`pastel_config.LIBRARY`), so the pair is PASTEL-LIB and
    PASTEL where PASTEL starts from Π0 alone, and PASTEL and PASTEL-NOLIB where it starts with the
    library; Bradley–Terry users at beta = 10 and, on PotholeWorld, at eps = 0.25.
    """
    pairs = [("PASTEL-LIB", "PASTEL"), ("PASTEL", "PASTEL-NOLIB")]
    regimes = [(r, REGIME_LABELS[r]) for r in ("beta10", "eps0.25")]
    lines = _beside(rows, stats, pairs, regimes, reach=True, named=True)
    if not lines:
        return []
    return [
        "",
        "## Starting from a library of trees: PASTEL-LIB and PASTEL-NOLIB",
        "",
        "A run with the library starts from Π0 and the env's library (`pastel_lite.library`): the best",
        "trees of EAs grown offline for random preference directions, none of them a true preference",
        "here. PASTEL does so on CartPole (PASTEL-NOLIB starts from Π0 alone) and not on PotholeWorld",
        "(PASTEL-LIB does; `pastel_config.LIBRARY`). Bradley–Terry users, paired over the same θ and seed.",
        "",
        "| env | user | with / without | with the library | without | runs | with − without "
        "| queries to 0.95 (with / without) |",
        "|---|---|---|---|---|---|---|---|",
        *lines,
    ]
