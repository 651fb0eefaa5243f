"""What PASTEL believes, as the labelling view shows it: feature shares, how sure, what a question tells.

`Belief` holds the particle posterior's mean share of weight per feature with its 10-90 % band,
the recommended tree's expected score and the probability that it is within `TOL` of the best
front tree, the current question's expected information, and, when the run keeps one, how the
satisficer model compares; `belief_html` draws it.

When the run keeps the satisficer model, how sure PASTEL is and what the question tells are the
two models' together, each weighed by its posterior probability (`sigmoid` of
`pastel.satisficer_odds`): the confidence is `(1 - s) * weighers' + s * satisficers'`
(`posterior.recommendation_confidence`, `satisficing.best_probability`), and the information is
the mutual information between the answer and the person under the mixture of both posteriors.
"""

from __future__ import annotations

import html
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from pastel_lite._numeric import sigmoid
from pastel_lite.pastel import PastelState, recommend_tree, recommendation_pool, satisficer_odds, weights
from pastel_lite.posterior import (
    answer_entropy,
    answer_information,
    answer_probability,
    expected_scores,
    normalise,
    recommendation_confidence,
    share_quantiles,
)
from pastel_lite.satisficing import (
    LikeliestRule,
    Rules,
    answer_chances,
    best_probability,
    expected_shares,
    likeliest_rule,
    rules,
)
from pastel_lite.tree_panels import _BAR, _GREY, _OK

SURE_CONFIDENCE = 0.95
"""Sure enough: P(recommended tree within `TOL` of the best front tree) at least this..."""
SURE_BITS = 0.05
"""...and the current question's expected information below this many bits."""
TOL = 0.02
"""Normalised score (0 = worst front tree, 1 = best) within which a tree counts as the best."""


def weight_shares(thetas: np.ndarray) -> np.ndarray:
    """Return each row of `thetas` (n, d) divided by its sum of absolute weights (zero rows stay 0)."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    total = np.abs(thetas).sum(axis=1, keepdims=True)
    return np.divide(thetas, total, out=np.zeros_like(thetas), where=total > 0)


@dataclass(frozen=True)
class Belief:
    """What the view says PASTEL believes in a state (see `belief`)."""

    mean: np.ndarray
    """(d,) posterior mean share of weight per feature."""
    band: np.ndarray
    """(2, d) its 10 % and 90 % posterior quantiles."""
    estimates: np.ndarray
    """(N, d) the anchored estimates' shares of weight (they steer the EAs)."""
    score: float
    """The recommended tree's expected normalised score among the front (1 = best)."""
    confidence: float
    """Posterior probability that the recommended tree is within `TOL` of the best front tree (both
    models weighed by their odds when the run keeps satisficers: see the module docstring)."""
    bits: float | None
    """Expected information of the current question's answer in bits, under the same mixture (None:
    no question)."""
    satisficer_odds: float | None = None
    """Posterior log odds that the person is a satisficer (`pastel.satisficer_odds`; None: no such model)."""
    rule: LikeliestRule | None = None
    """The likeliest satisficer's rule (None without the model)."""
    rule_share: float | None = None
    """While the satisficers lead: the recommended tree's expected share of the front their rules
    rank below it (`satisficing.expected_shares`); else None."""

    @property
    def sure(self) -> bool:
        """True when the view should say PASTEL is sure enough (see the module docstring)."""
        return self.confidence >= SURE_CONFIDENCE and (self.bits is None or self.bits < SURE_BITS)


_BELIEFS: OrderedDict[tuple[int, frozenset | None], tuple[PastelState, Belief | None]] = OrderedDict()
_BELIEFS_LOCK = threading.Lock()


def belief(state: PastelState, pair: tuple[int, int] | None) -> Belief | None:
    """Return the `Belief` of `state` with `pair` (candidate indices) asked, or None without a posterior.

    The last few are cached per state object (the view's prefetch computes them in advance).
    """
    key = (id(state), None if pair is None else frozenset(pair))
    with _BELIEFS_LOCK:
        hit = _BELIEFS.get(key)
    if hit is not None and hit[0] is state:
        return hit[1]
    result = _belief(state, pair)
    with _BELIEFS_LOCK:
        _BELIEFS[key] = (state, result)  # holding `state` keeps its id from being reused
        while len(_BELIEFS) > 16:
            _BELIEFS.popitem(last=False)
    return result


def _belief(state: PastelState, pair: tuple[int, int] | None) -> Belief | None:
    if state.particles is None:
        return None
    w = weights(state)
    pool = recommendation_pool(state)
    index = int(np.flatnonzero(pool == recommend_tree(state)[0])[0])
    F = state.F[pool]
    confidence = recommendation_confidence(state.particles, w, F, index, TOL)
    bits = None
    if pair is not None:
        diff = (state.F[pair[0]] - state.F[pair[1]])[None]
        bits = float(answer_information(state.particles, w, diff)[0] / np.log(2))
    shares_and_score = (
        w @ state.particles.directions,
        share_quantiles(state.particles, w, (0.1, 0.9)),
        weight_shares(state.estimates),
        float(expected_scores(state.particles, w, F)[index]),
    )
    if state.rule_log_weights is None:
        return Belief(*shares_and_score, confidence, bits)
    rule_set, rule_lw = rules(state.F.shape[1]), state.rule_log_weights
    odds = satisficer_odds(state)
    s = float(sigmoid(odds))  # the posterior probability of a satisficer
    confidence = (1.0 - s) * confidence + s * best_probability(rule_set, rule_lw, F, index, TOL)
    if pair is not None:
        bits = _mixed_bits(state, w, rule_set, pair, s, bits)
    return Belief(
        *shares_and_score,
        confidence,
        bits,
        odds,
        likeliest_rule(rule_set, rule_lw),
        float(expected_shares(rule_set, rule_lw, F)[index]) if odds > 0.0 else None,
    )


def _mixed_bits(
    state: PastelState, w: np.ndarray, rule_set: Rules, pair: tuple[int, int], s: float, weigher_bits: float
) -> float:
    """The bits the answer on `pair` tells about the person when a satisficer has probability `s`.

    The mutual information is `H(mean chance) - mean H(chance)` over every hypothesis; the
    weighers' part of the mean entropy is their `H(mean chance)` minus their own information.
    """
    a, b = state.F[pair[0]], state.F[pair[1]]
    q_weigher = answer_probability(state.particles, w, a - b)
    q_rules = answer_chances(rule_set, a, b)
    w_rules = normalise(state.rule_log_weights)
    q = (1.0 - s) * q_weigher + s * float(w_rules @ q_rules)
    h_weigher = float(answer_entropy(q_weigher)) - weigher_bits * np.log(2)
    h_rules = float(w_rules @ answer_entropy(q_rules))
    return float((answer_entropy(q) - (1.0 - s) * h_weigher - s * h_rules) / np.log(2))


def belief_svg(b: Belief, names: tuple[str, ...]) -> str:
    """Return an SVG chart of `b`: per feature a bar (posterior mean share), a line (10-90 %)
    and small grey dots (the anchored estimates)."""
    lo = min(0.0, float(b.estimates.min()))
    x0, width, row = 128, 280, 30
    height = 26 + row * len(names)

    def x(share: float) -> float:
        return x0 + width * (share - lo) / (1.0 - lo)

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{x0 + width + 16}" height="{height}" '
        'font-family="Helvetica, Arial, sans-serif" font-size="12">'
    ]
    for tick in (0.0, 0.25, 0.5, 0.75, 1.0):
        parts.append(
            f'<line x1="{x(tick):.1f}" y1="4" x2="{x(tick):.1f}" y2="{height - 18}" stroke="#ddd"/>'
            f'<text x="{x(tick):.1f}" y="{height - 5}" text-anchor="middle" fill="#555">'
            f"{tick:g}</text>"
        )
    for j, name in enumerate(names):
        y = 8 + row * j
        q10, q90 = b.band[0, j], b.band[1, j]
        parts.append(
            f'<text x="{x0 - 8}" y="{y + 13}" text-anchor="end">{html.escape(name.replace("_", " "))}</text>'
            f'<rect x="{x(0):.1f}" y="{y + 3}" width="{x(b.mean[j]) - x(0):.1f}" height="12" fill="{_BAR}"'
            ' fill-opacity="0.75"/>'
            '<g stroke="#000" stroke-width="2">'
            f'<line x1="{x(q10):.1f}" y1="{y + 9}" x2="{x(q90):.1f}" y2="{y + 9}"/>'
            f'<line x1="{x(q10):.1f}" y1="{y + 4}" x2="{x(q10):.1f}" y2="{y + 14}"/>'
            f'<line x1="{x(q90):.1f}" y1="{y + 4}" x2="{x(q90):.1f}" y2="{y + 14}"/></g>'
        )
        parts += [f'<circle cx="{x(s):.1f}" cy="{y + 20}" r="2" fill="{_GREY}"/>' for s in b.estimates[:, j]]
    return "".join(parts) + "</svg>"


def belief_html(b: Belief | None, names: tuple[str, ...], done: bool) -> str:
    """Return the plot and the sentences under it: what PASTEL believes and how sure it is."""
    if b is None:
        return (
            "<i>This configuration keeps no posterior (the paper's selection and vote), so the view "
            "cannot say how sure PASTEL is.</i>"
        )
    question = (
        ""
        if b.bits is None
        else f" The current question's answer would tell it <b>{b.bits:.2f} bits</b> on average."
    )
    lines = [
        '<div style="font-weight:bold;font-size:13px">What PASTEL thinks you value</div>',
        belief_svg(b, names),
        '<div style="font-size:12px;color:#444;max-width:440px">Bar: the posterior mean share of your '
        "weight on each feature; black line: the range it lies in with 80 % probability (10-90 %). "
        "The posterior picks the questions and the recommendation. Grey dots: the anchored estimates "
        "that only steer the search for new trees.</div>",
        f'<div style="font-size:13px;margin-top:6px;max-width:440px">PASTEL is <b>{100 * b.confidence:.0f} %'
        f"</b> sure the recommended tree is within {TOL} of the best tree it knows (normalised score: "
        f"1 = best, 0 = worst tree of the current front).{question}</div>",
    ]
    if b.satisficer_odds is not None and b.satisficer_odds > 0.0 and b.rule is not None:
        r, odds = b.rule, np.exp(min(b.satisficer_odds, 50.0))
        bar = f"{r.low:.2f}" if r.high - r.low < 0.005 else f"{r.low:.2f}-{r.high:.2f}"
        lines.append(
            f'<div style="font-size:13px;margin-top:6px;max-width:440px">Your answers fit a rule better '
            f"than weights (odds {odds:.0f} : 1): <b>{html.escape(names[r.first].replace('_', ' '))} at "
            f"least {bar}, then the most {html.escape(names[r.last].replace('_', ' '))}</b>. The "
            "recommendation follows the rule, unless you preferred the weights' pick when asked. The "
            "chart is the weights' view; the sureness above weighs both views by these odds.</div>"
        )
    if b.sure:
        lines.append(
            f'<div style="color:{_OK};font-weight:bold;font-size:13px;margin-top:4px">Sure enough: '
            "more answers are unlikely to change the recommendation. Press Finish when you like."
            "</div>"
        )
    elif done:
        lines.append('<div style="font-size:13px;margin-top:4px">All questions answered.</div>')
    return "".join(lines)
