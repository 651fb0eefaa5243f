"""Simulated users: Bradley–Terry answers to "which of these two trees do you prefer?".

A user with preference weights `theta` gives tree features `f` the utility `v = theta @ f` and
prefers `a` to `b` with probability `sigmoid(beta * (v_a - v_b))` (paper Eq. 3). Large `beta`
means a consistent user, `beta = 0` a coin flipper, `beta = math.inf` a perfectly rational one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite._numeric import as_finite, sigmoid

if TYPE_CHECKING:
    from pastel_lite.trees import Tree

__all__ = [
    "DriftingUser",
    "HiddenFeatureUser",
    "LapseUser",
    "LexicographicUser",
    "SimulatedUser",
    "SkipUser",
    "TieUser",
    "as_finite",
    "noise_beta",
    "prefer_probability",
    "sigmoid",
]


def _check_beta(beta: float) -> float:
    beta = float(beta)
    if math.isnan(beta) or beta < 0:
        raise ValueError(f"beta must be a number >= 0 (or math.inf), got {beta}")
    return beta


def prefer_probability(v_a: ArrayLike, v_b: ArrayLike, beta: float) -> np.ndarray:
    """Bradley–Terry probability that `a` is preferred to `b`: `sigmoid(beta * (v_a - v_b))`.

    `v_a`, `v_b` are utilities (broadcast together). `beta = math.inf` gives 1, 0, or 0.5 at ties.

    >>> float(prefer_probability(1.0, 0.2, beta=3.0))  # doctest: +ELLIPSIS
    0.9168...
    >>> prefer_probability([1.0, 0.0, 0.5], 0.5, beta=math.inf).tolist()
    [1.0, 0.0, 0.5]
    """
    beta = _check_beta(beta)
    gap = as_finite(v_a, "v_a", "any") - as_finite(v_b, "v_b", "any")
    if math.isinf(beta):
        return 0.5 + 0.5 * np.sign(gap)
    with np.errstate(over="ignore"):  # beta * gap beyond 1e308 is just +-inf; sigmoid handles it
        return sigmoid(beta * gap)


class SimulatedUser:
    """A Bradley–Terry user with true weights `theta` (d,) and inverse temperature `beta`.

    Each answer draws exactly one uniform number from `rng`, so two users sharing a seed see
    the same random numbers whatever their `beta` (common random numbers).
    """

    def __init__(self, theta: ArrayLike, beta: float, rng: np.random.Generator) -> None:
        self.theta = as_finite(theta, "theta", "(d,)", ndim=1)
        self.beta = _check_beta(beta)
        self.rng = rng

    def utility(self, F: ArrayLike) -> np.ndarray:
        """Utilities `F @ theta` of feature rows `F` (..., d)."""
        return self._features(F, "F") @ self.theta

    def probability(self, f_a: ArrayLike, f_b: ArrayLike) -> float:
        """Probability that this user prefers `a` (features `f_a`, (d,)) to `b`."""
        v_a, v_b = self._features(f_a, "f_a") @ self.theta, self._features(f_b, "f_b") @ self.theta
        return float(prefer_probability(v_a, v_b, self.beta))

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> int:
        """Return 1 if the user prefers `a` (features `f_a`, (d,)) to `b` (`f_b`), else 0."""
        return int(self.rng.random() < self.probability(f_a, f_b))

    def _features(self, f: ArrayLike, name: str) -> np.ndarray:
        f = as_finite(f, name, f"(..., {self.theta.size})")
        if f.ndim == 0 or f.shape[-1] != self.theta.size:
            raise ValueError(
                f"{name} must have {self.theta.size} features (last axis) to match theta, got shape {f.shape}"
            )
        return f

    def __repr__(self) -> str:
        theta = ", ".join(f"{t:.3g}" for t in self.theta)
        return f"SimulatedUser(theta=[{theta}], beta={self.beta:g})"


def noise_beta(theta: ArrayLike, F: ArrayLike, eps: float) -> float:
    """The `beta` at which the best row of `F` (m, d) beats the worst with probability `1 - eps`.

    `beta = ln((1 - eps) / eps) / (v_best - v_worst)`, `v = F @ theta` (docs/DESIGN.md, "Simulated users");
    `eps` in (0, 0.5): 0.05 is the paper's "easy" regime, 0.25 "medium".
    """
    theta = as_finite(theta, "theta", "(d,)", ndim=1)
    F = as_finite(F, "F", f"(m, {theta.size})", ndim=2)
    if F.shape[1] != theta.size:
        raise ValueError(f"F must have shape (m, {theta.size}) to match theta, got {F.shape}")
    if not 0.0 < eps < 0.5:
        raise ValueError(f"eps must lie in (0, 0.5) (0.05 easy, 0.25 medium), got {eps}")
    v = F @ theta
    gap = float(v.max() - v.min())
    if gap <= 0:
        raise ValueError("every row of F has the same utility under theta; beta is undefined")
    return math.log((1.0 - eps) / eps) / gap


# Users who are not Bradley–Terry on the model's features (after B-Pref's simulated teachers:
# mistakes, "about the same", skips, and users who decide by thresholds or whose taste moves).
# Each answers 1 (a preferred), 0 (b preferred), 0.5 (about the same) or, for a skip, None.


class LapseUser:
    """Answers like `base`, but with probability `eps`, whatever the utility gap, the other way.

    Draws one uniform number per answer from its own `rng` (the base draws from its own).
    """

    def __init__(self, base: SimulatedUser, eps: float, rng: np.random.Generator) -> None:
        if not 0.0 <= eps <= 1.0:
            raise ValueError(f"eps (the mistake rate) must lie in [0, 1], got {eps}")
        self.base, self.eps, self.rng = base, float(eps), rng

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> float:
        """Return the base user's answer, flipped with probability `eps`."""
        o = self.base.answer(f_a, f_b)
        return float(1 - o) if self.rng.random() < self.eps else float(o)

    def __repr__(self) -> str:
        return f"LapseUser({self.base!r}, eps={self.eps:g})"


class TieUser:
    """Says "about the same" (0.5) when the utility gap is below `delta`, else answers like `base`."""

    def __init__(self, base: SimulatedUser, delta: float) -> None:
        if not delta >= 0.0:
            raise ValueError(f"delta (the smallest gap the user notices) must be >= 0, got {delta}")
        self.base, self.delta = base, float(delta)

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> float:
        """Return 0.5 if `|v_a - v_b| < delta`, else the base user's answer."""
        gap = float(self.base.utility(f_a) - self.base.utility(f_b))
        return 0.5 if abs(gap) < self.delta else float(self.base.answer(f_a, f_b))

    def __repr__(self) -> str:
        return f"TieUser({self.base!r}, delta={self.delta:g})"


class SkipUser:
    """Skips a question (answers None) with probability `p_skip`, else answers like `base`."""

    def __init__(self, base: SimulatedUser, p_skip: float, rng: np.random.Generator) -> None:
        if not 0.0 <= p_skip < 1.0:
            raise ValueError(f"p_skip must lie in [0, 1) (1 would never answer), got {p_skip}")
        self.base, self.p_skip, self.rng = base, float(p_skip), rng

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> float | None:
        """Return None (skipped) with probability `p_skip`, else the base user's answer."""
        if self.rng.random() < self.p_skip:
            return None
        return float(self.base.answer(f_a, f_b))

    def __repr__(self) -> str:
        return f"SkipUser({self.base!r}, p_skip={self.p_skip:g})"


class LexicographicUser:
    """Decides by thresholds, feature by feature: "return must be high; then the simplest".

    For each `(feature, threshold)` in `rules`, in order: if exactly one tree reaches the
    threshold on that feature (`f[feature] >= threshold`), it is preferred. If both or neither
    do, the next rule decides. After the last rule the higher value of `last` wins (0.5 if equal).
    Deterministic: no random numbers.
    """

    def __init__(self, rules: list[tuple[int, float]], last: int) -> None:
        if not rules:
            raise ValueError("rules must hold at least one (feature index, threshold) pair")
        for feature, threshold in rules:
            if not (isinstance(feature, (int, np.integer)) and feature >= 0 and math.isfinite(threshold)):
                raise ValueError(
                    f"each rule must be (feature index >= 0, finite threshold), got {(feature, threshold)}"
                )
        self.rules = [(int(i), float(t)) for i, t in rules]
        self.last = int(last)

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> float:
        """Return 1 or 0 by the first rule only one tree passes, else by `last`, else 0.5."""
        return float(
            self.preference(as_finite(f_a, "f_a", "(d,)", ndim=1), as_finite(f_b, "f_b", "(d,)", ndim=1))
        )

    def preference(self, f_a: ArrayLike, F_b: ArrayLike) -> np.ndarray:
        """Return `answer(f_a, f_b)` for every row `f_b` of `F_b` `(m, d)` (or one `(d,)`): 1, 0 or 0.5."""
        a = as_finite(f_a, "f_a", "(d,)", ndim=1)
        B = as_finite(F_b, "F_b", "(m, d) or (d,)")
        top = max(i for i, _ in self.rules + [(self.last, 0.0)])
        if B.ndim not in (1, 2) or B.shape[-1] != a.size or a.size <= top:
            raise ValueError(
                f"f_a and the rows of F_b must have the same length > {top}, got {a.size} and {B.shape}"
            )
        out = 0.5 + 0.5 * np.sign(a[self.last] - B[..., self.last])
        decided = np.zeros(B.shape[:-1], dtype=bool)
        for feature, threshold in self.rules:
            pass_a, pass_b = a[feature] >= threshold, B[..., feature] >= threshold
            now = (pass_b != pass_a) & ~decided
            out = np.where(now, 1.0 if pass_a else 0.0, out)
            decided |= now
        return out

    def __repr__(self) -> str:
        return f"LexicographicUser(rules={self.rules}, last={self.last})"


class DriftingUser:
    """A Bradley–Terry user whose weights move from `theta_start` to `theta_end` over `n` answers.

    Answer `k` (0-based) uses `theta_start + min(k / (n - 1), 1) * (theta_end - theta_start)`;
    `.theta` is the weights of the next answer.
    """

    def __init__(
        self, theta_start: ArrayLike, theta_end: ArrayLike, n: int, beta: float, rng: np.random.Generator
    ) -> None:
        self.start = as_finite(theta_start, "theta_start", "(d,)", ndim=1)
        self.end = as_finite(theta_end, "theta_end", f"({self.start.size},)", ndim=1)
        if self.end.shape != self.start.shape:
            raise ValueError(f"theta_end must have shape {self.start.shape}, got {self.end.shape}")
        if n < 2:
            raise ValueError(f"n (the answers over which the weights drift) must be >= 2, got {n}")
        self.n, self.answered = int(n), 0
        self.user = SimulatedUser(self.start, beta, rng)

    @property
    def theta(self) -> np.ndarray:
        """The weights the next answer uses."""
        share = min(self.answered / (self.n - 1), 1.0)
        return self.start + share * (self.end - self.start)

    def answer(self, f_a: ArrayLike, f_b: ArrayLike) -> float:
        """Answer with the current weights, then move them one step on."""
        self.user.theta = self.theta
        self.answered += 1
        return float(self.user.answer(f_a, f_b))

    def __repr__(self) -> str:
        return f"DriftingUser(answered={self.answered} of {self.n}, beta={self.user.beta:g})"


class HiddenFeatureUser:
    """A Bradley–Terry user whose utility also counts something the feature map does not contain.

    Utility `theta @ f + weight * hidden(tree)`, e.g. `hidden` = the share of pothole-free
    steps or how close the cart stays to the centre, in [0, 1]. It is given the trees
    (`wants_trees`: the loop calls `answer(f_a, f_b, trees=(tree_a, tree_b))`, `pastel.ask`).
    Draws one uniform number per answer from `base.rng`, like `base`.
    """

    wants_trees = True

    def __init__(self, base: SimulatedUser, hidden: Callable[[Tree], float], weight: float) -> None:
        if not math.isfinite(weight):
            raise ValueError(f"weight (of the hidden feature) must be finite, got {weight}")
        self.base, self.hidden, self.weight = base, hidden, float(weight)

    def utility(self, f: ArrayLike, tree: Tree) -> float:
        """This user's utility of a tree with features `f` (d,)."""
        return float(self.base.utility(f)) + self.weight * float(self.hidden(tree))

    def answer(self, f_a: ArrayLike, f_b: ArrayLike, trees: tuple[Tree, Tree] | None = None) -> float:
        """Return 1 if the user prefers `a` to `b` (their features and `trees`), else 0."""
        if trees is None:
            raise ValueError("a HiddenFeatureUser needs the two trees: ask it through pastel.ask")
        gap = self.utility(f_a, trees[0]) - self.utility(f_b, trees[1])
        return float(self.base.rng.random() < float(prefer_probability(gap, 0.0, self.base.beta)))

    def __repr__(self) -> str:
        return f"HiddenFeatureUser({self.base!r}, weight={self.weight:g})"
