"""The grid of the paper's §5 experiments: the 35 true preferences, the methods and the user-noise regimes.

The ground floor of the experiments, imported by the runs and by the report alike (it imports
neither): one list of methods and one of regimes, from which Table 3's rows (`ABLATIONS`) and
Table 2's row labels (`REGIME_LABELS`) are derived.
"""

from __future__ import annotations

import itertools

import numpy as np


def true_preferences(d: int = 4, step: float = 0.25) -> np.ndarray:
    """Return every non-negative (d,) vector with entries in {0, step, .., 1} summing to 1: (35, 4).

    Rows in lexicographic order of their entries.
    """
    k = round(1 / step)
    if not np.isclose(k * step, 1.0) or d < 1:
        raise ValueError(f"step must divide 1 (e.g. 0.25) and d >= 1, got step={step}, d={d}")
    grid = [c for c in itertools.product(range(k + 1), repeat=d) if sum(c) == k]
    return np.array(grid, dtype=float) / k


_PAPER_ELICITATION = {"selection": "cosine", "recommendation": "vote"}
METHODS: dict[str, dict] = {
    "PASTEL": {},
    "PASTEL-DTEA": {"use_ea": False},
    "PASTEL-ITER": {"iterative": False},
    "PASTEL-PFF": {"pareto": False},
    "PASTEL-CSS": {"selection": "random"},
    "PASTEL-EQ7": _PAPER_ELICITATION,
    "PASTEL-EQ8": {"estimator": "sgd", "nonnegative": False, **_PAPER_ELICITATION},
    "PASTEL-FORGET": {"forget": 0.9},
    "PASTEL-INFO": {"selection": "information"},
    "PASTEL-LIB": {"library": True},
    "PASTEL-NOLIB": {"library": False},
    "RDPS": {},
    "VIPER": {},
}
"""Method -> its `PastelConfig` flags (docs/DESIGN.md, "Ablations and baselines"). Two rows undo our
defaults: PASTEL-EQ7 asks pairs by the paper's Eq. 7 and recommends by its vote (instead of the
particle posterior); PASTEL-EQ8 is the paper's elicitation as written, Eq. 7 and the vote on its
own estimates (one unconstrained Eq. 8 step per answer). PASTEL-FORGET discounts an answer by 0.9
per later query (`PastelConfig.forget`), for people whose preference drifts; PASTEL-INFO asks the
pair whose answer tells most about theta itself, scale included (`selection="information"`),
where PASTEL asks about theta's direction alone. PASTEL-LIB starts from Π0 and the env's library of
trees grown offline for random preferences (`PastelConfig.library`, `pastel_lite.library`), and
PASTEL-NOLIB from Π0 alone; each is run only where it differs from PASTEL, which starts with the
library on CartPole and without it on PotholeWorld (`pastel_config.LIBRARY`). These four are run
with the people (`experiments people`), not in Table 3."""

BASELINES = ("RDPS", "VIPER")
"""The methods that are not PASTEL variants (their `METHODS` flags are empty)."""
EXTENSIONS = ("PASTEL-FORGET", "PASTEL-INFO", "PASTEL-LIB", "PASTEL-NOLIB")
"""PASTEL variants that are not the paper's ablations: run with the people, not in Table 3."""
ABLATIONS = tuple(m for m in METHODS if m not in BASELINES + EXTENSIONS)
"""The rows of Table 3, in order: PASTEL and its variants (`METHODS` without the baselines and
`EXTENSIONS`)."""

REGIMES: dict[str, tuple[str, float]] = {
    "beta10": ("beta", 10.0),
    "eps0.05": ("eps", 0.05),
    "eps0.25": ("eps", 0.25),
}
"""User noise: a fixed beta, or the beta at which Π0's best beats its worst w.p. 1 - eps."""

_PAPER_REGIME_NAMES = {"beta10": "easy", "eps0.25": "medium"}
REGIME_LABELS: dict[str, str] = {
    name: f"{'β' if kind == 'beta' else 'ε'} = {value:g}"
    + (f' (paper: "{_PAPER_REGIME_NAMES[name]}")' if name in _PAPER_REGIME_NAMES else "")
    for name, (kind, value) in REGIMES.items()
}
"""Regime name -> its row label in Table 2 (made from `REGIMES` and the paper's names for two of them)."""

PEOPLE: dict[str, tuple[str, float]] = {
    "lapse0.1": ("lapse", 0.1),
    "ties0.05": ("ties", 0.05),
    "skip0.25": ("skip", 0.25),
    "drift": ("drift", 17),
    "hidden": ("hidden", 0.5),
    "satisficer": ("satisficer", 0.9),
}
"""Simulated people who are not Bradley–Terry (`users.py`), each built on the run's theta (`experiments
people`; not part of `all`). Around a β = 10 user and scored under theta: `lapse` answers the other
way at rate `value` whatever the gap; `ties` says "about the same" below a utility gap of `value`;
`skip` skips a question with probability `value`; `drift`'s weights move over the session from true
preference `(i + value) % 35` to the run's own `i`. Two the features cannot describe, each scored
by its own utility (`person_scores`, `OWN_SCORE`): `hidden` is a β = 10 user who also values
something the features lack, with weight `value`; `satisficer` wants theta's top feature at `value`
of the best known tree's, then the most of its second (no noise; run for `satisficer_thetas()`)."""

OWN_SCORE = ("hidden", "satisficer")
"""The kinds of person scored by their own utility among known trees, not by theta's bounds."""


def priorities(theta: np.ndarray) -> tuple[int, int]:
    """Return `theta`'s two heaviest features, heaviest first (ties: the lower index first)."""
    first, second = np.argsort(-np.asarray(theta, dtype=float), kind="stable")[:2]
    return int(first), int(second)


def satisficer_thetas() -> list[int]:
    """Return the true preferences a satisficer is run for: the first of each distinct `priorities`.

    A satisficer sees only theta's two heaviest features, so the 35 true preferences make 12
    distinct people; running each once per seed keeps n honest.
    """
    first: dict[tuple[int, int], int] = {}
    for i, theta in enumerate(true_preferences()):
        first.setdefault(priorities(theta), i)
    return sorted(first.values())


def own_scored(regime: str) -> bool:
    """Whether runs of `regime` are scored by the person's own utility (`OWN_SCORE`), not theta's bounds."""
    return regime in PEOPLE and PEOPLE[regime][0] in OWN_SCORE


PEOPLE_LABELS: dict[str, str] = {
    "lapse0.1": "mistakes at 10 % whatever the gap",
    "ties0.05": '"about the same" below a gap of 0.05',
    "skip0.25": "skips 25 % of the questions",
    "drift": "weights drift from another θ to θ",
    "hidden": "also values what the features lack (weight 0.5)",
    "satisficer": "θ's top feature at 90 % of the best, then its second",
}
"""Person name -> its row label in the people table."""
