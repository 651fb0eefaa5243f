"""A second model of the person: a satisficer, who wants enough of one feature, then the most of another.

The particle posterior (`posterior.py`) assumes a weigher: a person who adds the features up with
weights and answers by the Bradley–Terry chance of the difference. Many people decide otherwise:
"the return must be high enough; then the simplest". No weights describe that, and a weigher's
posterior fitted to such answers recommends a tree that over- or under-shoots the bar
(docs/DECISIONS.md, "People who are not Bradley–Terry" and "Weigher or satisficer?").

This module keeps a posterior over satisficers next to the weighers' one. A **rule** is a
feature `first`, a bar `threshold` on it and a feature `last`: of two trees, the one that alone
reaches the bar (`f[first] >= threshold`) is preferred; if both or neither do, the more of `last`
wins, and equal `last` is "about the same". The person follows the rule except for a slip at
rate `lapse`. The prior is uniform over every `first`, every `last != first`, 101 bars in [0, 1]
(the features' range) and the `LAPSES`.

- `log_likelihood` is each rule's log-likelihood of one answer; a run adds them up per answer, as
  it does for the particles.
- `log_odds` compares the two models by their evidence, the mean likelihood of the answers over
  each prior: it is positive when satisficers explain the answers better than weighers (with
  `prior` the prior probability of a satisficer).
- `expected_shares` is each tree's posterior mean share of the candidates its rule ranks below it
  (ties half), the satisficer's counterpart of `posterior.expected_scores`;
  `recommend_satisficing` takes its argmax.
- `answer_chances` and `best_probability` are the labelling view's: what the rules expect of an
  answer, and how sure they are that a tree is as good as the best.
- `likeliest_rule` is what the labelling view says: the likeliest (first, last) and the range of
  its bar.

The loop (`pastel.propose`, `pastel.recommend_tree`, `PastelConfig.satisficers`) uses the rules
only while they explain the answers better: it then asks the two models' picks against each
other and recommends the one the person prefers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from pastel_lite._numeric import as_finite

THRESHOLDS = np.linspace(0.0, 1.0, 101)
"""The bars a rule can set on its first feature (the features lie in [0, 1])."""
LAPSES = (0.01, 0.05, 0.1, 0.2)
"""How often a satisficer may answer against its own rule; each is a rule of its own in the prior."""
TOP_RULES = 256
"""Distinct rules (first, bar, last), heaviest first, that `expected_shares` averages over."""
_CHUNK = 1 << 21  # rule x tree x tree entries compared at once in `expected_shares` (bounds memory)


@dataclass(frozen=True, eq=False)
class Rules:
    """The prior's satisficers, one per row: `(first, threshold, last, lapse)`, each (R,)."""

    first: np.ndarray
    threshold: np.ndarray
    last: np.ndarray
    lapse: np.ndarray
    key: np.ndarray = field(init=False, repr=False)
    """(R,) the index of each rule's (first, threshold, last) among the distinct ones, lapse aside."""
    representative: np.ndarray = field(init=False, repr=False)
    """(distinct,) the first row of each distinct (first, threshold, last)."""

    def __post_init__(self) -> None:
        triples = np.stack([self.first, self.threshold, self.last], axis=1)
        _, first_rows, key = np.unique(triples, axis=0, return_index=True, return_inverse=True)
        object.__setattr__(self, "key", key.ravel())
        object.__setattr__(self, "representative", first_rows)

    def __len__(self) -> int:
        return len(self.first)

    def __repr__(self) -> str:
        return f"Rules({len(self)} satisficers on {int(self.first.max()) + 1} features)"


@lru_cache(maxsize=8)
def rules(d: int) -> Rules:
    """Return the prior's rules for `d` features: every first, bar in `THRESHOLDS`, last != first, lapse."""
    if d < 2:
        raise ValueError(f"a satisficer needs at least 2 features (one bar, one to maximise), got d={d}")
    grid = [(i, t, j, e) for i in range(d) for t in THRESHOLDS for j in range(d) if j != i for e in LAPSES]
    first, threshold, last, lapse = (np.array(column) for column in zip(*grid))
    return Rules(first.astype(int), threshold.astype(float), last.astype(int), lapse.astype(float))


def prefers(rule_set: Rules, f_a: ArrayLike, f_b: ArrayLike) -> np.ndarray:
    """Return what each rule answers on trees with features `f_a`, `f_b` (d,): 1 (a), 0 (b) or 0.5."""
    a = as_finite(f_a, "f_a", "(d,)", ndim=1)
    b = as_finite(f_b, "f_b", "(d,)", ndim=1)
    d = int(max(rule_set.first.max(), rule_set.last.max())) + 1
    if a.shape != b.shape or a.size < d:
        raise ValueError(f"f_a and f_b must both have the rules' {d} features, got {a.shape} and {b.shape}")
    pass_a, pass_b = a[rule_set.first] >= rule_set.threshold, b[rule_set.first] >= rule_set.threshold
    by_last = 0.5 + 0.5 * np.sign(a[rule_set.last] - b[rule_set.last])
    return np.where(pass_a != pass_b, pass_a.astype(float), by_last)


def log_likelihood(rule_set: Rules, f_a: ArrayLike, f_b: ArrayLike, o: float) -> np.ndarray:
    """Return each rule's (R,) log-likelihood of answer `o` (1, 0 or 0.5) on trees `f_a`, `f_b`.

    A rule that prefers a answers 1 with chance `1 - lapse`; one that calls them equal, 0.5. Like
    the weighers' likelihood, "about the same" counts half a win and half a loss:
    `o log q + (1 - o) log(1 - q)` with `q` the rule's chance of preferring a.
    """
    if o not in (0.0, 0.5, 1.0):
        raise ValueError(f"an answer must be 1, 0 or 0.5, got {o!r}")
    q = answer_chances(rule_set, f_a, f_b)
    return o * np.log(q) + (1.0 - o) * np.log1p(-q)


def answer_chances(rule_set: Rules, f_a: ArrayLike, f_b: ArrayLike) -> np.ndarray:
    """Return each rule's (R,) chance of preferring a: `1 - lapse`, `lapse`, or 0.5 if it calls them equal."""
    p = prefers(rule_set, f_a, f_b)
    return np.where(p == 1.0, 1.0 - rule_set.lapse, np.where(p == 0.0, rule_set.lapse, 0.5))


def log_evidence(log_weights: ArrayLike) -> float:
    """Return the log of the mean of `exp(log_weights)`: the answers' likelihood averaged over a prior."""
    w = as_finite(log_weights, "log_weights", "(P,)", ndim=1)
    if w.size == 0:
        raise ValueError("log_weights must hold at least one prior draw")
    return float(logsumexp(w) - math.log(w.size))


def log_odds(rule_log_weights: ArrayLike, particle_log_weights: ArrayLike, prior: float) -> float:
    """Return the posterior log odds that the person is a satisficer rather than a weigher.

    `rule_log_weights` (R,) and `particle_log_weights` (P,) are each prior draw's log-likelihood of
    the answers so far; `prior` in (0, 1) is the prior probability of a satisficer.
    """
    if not 0.0 < prior < 1.0:
        raise ValueError(f"prior must be in (0, 1), got {prior}")
    return (
        math.log(prior / (1.0 - prior)) + log_evidence(rule_log_weights) - log_evidence(particle_log_weights)
    )


def _distinct_weights(rule_set: Rules, log_weights: np.ndarray, top: int) -> tuple[np.ndarray, np.ndarray]:
    """The `top` heaviest distinct rules (a representative row of each) and their weights, summing to 1."""
    w = np.exp(log_weights - log_weights.max())
    merged = np.bincount(rule_set.key, weights=w)
    keep = np.argsort(-merged, kind="stable")[:top]
    return rule_set.representative[keep], merged[keep] / merged[keep].sum()


def _ranked(
    rule_set: Rules, log_weights: ArrayLike, F: ArrayLike, top: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Under each of the `top` heaviest distinct rules: which rows of `F` (m, d) reach its bar and
    their `last` feature, both (K, m), and the rules' weights (K,), summing to 1."""
    F = as_finite(F, "F", "(m, d)", ndim=2)
    lw = as_finite(log_weights, "log_weights", "(R,)", ndim=1)
    if F.shape[0] == 0 or lw.shape != (len(rule_set),):
        raise ValueError(
            f"need F (m, d) with m >= 1 and one log-weight per rule, got {F.shape} and {lw.shape}"
        )
    rows, w = _distinct_weights(rule_set, lw, top)
    passes = F[:, rule_set.first[rows]].T >= rule_set.threshold[rows][:, None]
    return passes, F[:, rule_set.last[rows]].T, w


def expected_shares(
    rule_set: Rules, log_weights: ArrayLike, F: ArrayLike, top: int = TOP_RULES
) -> np.ndarray:
    """Return each row's (m,) posterior mean share of the rows of `F` (m, d) its rule ranks below it.

    A tie counts half (a row ties itself). Averaged over the `top` heaviest distinct rules
    (lapses merged), with weights from `log_weights` (R,).
    """
    passes, last, w = _ranked(rule_set, log_weights, F, top)
    shares = np.zeros(passes.shape[1])
    step = max(1, _CHUNK // passes.shape[1] ** 2)
    for k in range(0, len(w), step):
        p, v = passes[k : k + step], last[k : k + step]
        by_last = 0.5 + 0.5 * np.sign(v[:, :, None] - v[:, None, :])
        # (k, m, m): whether the row beats the column, under each of k rules
        beats = np.where(p[:, :, None] != p[:, None, :], p[:, :, None], by_last)
        shares += w[k : k + step] @ beats.mean(axis=2)
    return shares


def best_probability(
    rule_set: Rules, log_weights: ArrayLike, F: ArrayLike, index: int, tol: float = 0.02, top: int = TOP_RULES
) -> float:
    """Return the posterior probability that row `index` of `F` (m, d) is within `tol` of the best, by rule.

    Under a rule a row is beaten by one that reaches the bar when it does not, or by one on the
    same side of the bar with more than `tol` more of `last` (the satisficer's counterpart of
    `posterior.recommendation_confidence`); over the `top` heaviest distinct rules, as in
    `expected_shares`.
    """
    passes, last, w = _ranked(rule_set, log_weights, F, top)
    if not 0 <= index < passes.shape[1]:
        raise ValueError(f"index must be a row of F (0..{passes.shape[1] - 1}), got {index}")
    if not tol >= 0:
        raise ValueError(f"tol must be a non-negative feature difference, got {tol}")
    mine, mine_last = passes[:, index : index + 1], last[:, index : index + 1]
    beaten = (passes & ~mine) | ((passes == mine) & (last > mine_last + tol))
    return float(w @ ~beaten.any(axis=1))


def recommend_satisficing(rule_set: Rules, log_weights: ArrayLike, F: ArrayLike, top: int = TOP_RULES) -> int:
    """Return the row of `F` (m, d) with the highest `expected_shares` (ties: the first)."""
    return int(np.argmax(expected_shares(rule_set, log_weights, F, top)))


@dataclass(frozen=True)
class LikeliestRule:
    """The likeliest satisficer: feature `first` at a bar in `[low, high]` (10-90 % of the posterior
    given that pair of features), then the most of `last`; `share` is that pair's posterior weight."""

    first: int
    last: int
    low: float
    high: float
    share: float


def likeliest_rule(rule_set: Rules, log_weights: ArrayLike) -> LikeliestRule:
    """Return the (first, last) of most posterior weight and the 10-90 % range of its bar."""
    lw = as_finite(log_weights, "log_weights", "(R,)", ndim=1)
    if lw.shape != (len(rule_set),):
        raise ValueError(f"need one log-weight per rule ({len(rule_set)}), got {lw.shape}")
    w = np.exp(lw - lw.max())
    w /= w.sum()
    d = int(rule_set.first.max()) + 1
    pairs = rule_set.first * d + rule_set.last
    best = int(np.argmax(np.bincount(pairs, weights=w, minlength=d * d)))
    mine = pairs == best
    order = np.argsort(rule_set.threshold[mine], kind="stable")
    bars, cumulative = rule_set.threshold[mine][order], np.cumsum(w[mine][order]) / w[mine].sum()
    low, high = (float(bars[min(np.searchsorted(cumulative, q), len(bars) - 1)]) for q in (0.1, 0.9))
    return LikeliestRule(best // d, best % d, low, high, float(w[mine].sum()))
