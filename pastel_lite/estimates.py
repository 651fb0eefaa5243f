"""The ensemble of preference estimates: init, update (paper Eq. 8), refit, vote.

`estimates` is an (N, d) array, one estimate `theta_j` per row. Every estimate sees the same
answers; they differ by their Xavier initialisation, which is what makes the ensemble diverse.
`update` is the paper's one stochastic-gradient step per answer; `fit_estimates` refits each
estimate on all answers so far, anchored to its own initial draw (an anchored ensemble, whose
members behave like samples of the Bradley–Terry posterior). The paper's query selection on the
estimates (Eq. 7: `pair_scores`, `diff_scores`, `select_pair`, `lowest_fresh_pair`) lives in
`pastel_lite.selection` with the other pair rules and is re-exported here. Cosine similarity with a
zero vector is defined as 0 (as in scikit-learn's `cosine_similarity`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite._numeric import as_finite, sigmoid
from pastel_lite.selection import (  # Eq. 7, re-exported for existing imports
    diff_scores as diff_scores,
    lowest_fresh_pair as lowest_fresh_pair,
    pair_scores as pair_scores,
    select_pair as select_pair,
)

ANSWERS = (0.0, 0.5, 1.0)
"""Allowed answers `o`: 1 = `a` preferred, 0 = `b` preferred, 0.5 = "about the same"."""


def _estimates(estimates: ArrayLike) -> np.ndarray:
    return as_finite(estimates, "estimates", "(n, d)", ndim=2)


def _features(F: ArrayLike, name: str, d: int, ndim: int = 2) -> np.ndarray:
    shape = f"(m, {d})" if ndim == 2 else f"({d},)"
    F = as_finite(F, name, shape, ndim=ndim)
    if F.shape[-1] != d:
        raise ValueError(f"{name} must have shape {shape} to match estimates (n, {d}), got {F.shape}")
    return F


def _positive(x: float, name: str) -> float:
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {x}")
    return float(x)


def init_estimates(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """Return (n, d) Xavier-uniform estimates: every entry `U(-r, r)` with `r = sqrt(6 / d)`."""
    if n < 1 or d < 1:
        raise ValueError(f"need n >= 1 estimates and d >= 1 features, got n={n}, d={d}")
    r = math.sqrt(6.0 / d)
    return rng.uniform(-r, r, size=(n, d))


def update(estimates: ArrayLike, f_a: ArrayLike, f_b: ArrayLike, o: float, alpha: float) -> np.ndarray:
    """Return new (n, d) estimates after answer `o` on pair (a, b) (paper Eq. 8).

    `theta += alpha * (o - sigmoid(theta @ (f_a - f_b))) * (f_a - f_b)`: one gradient-ascent step
    on the Bradley–Terry log-likelihood of the answer. `o` in {0, 0.5, 1} (see `ANSWERS`).
    """
    E = _estimates(estimates)
    diff = _features(f_a, "f_a", E.shape[1], ndim=1) - _features(f_b, "f_b", E.shape[1], ndim=1)
    if o not in ANSWERS:
        raise ValueError(f"o must be 1 (a preferred), 0 (b preferred) or 0.5 (about the same), got {o}")
    alpha = _positive(alpha, "alpha")
    return E + alpha * (o - sigmoid(E @ diff))[:, None] * diff


def fit_estimates(
    anchors: ArrayLike,
    diffs: ArrayLike,
    answers: ArrayLike,
    prior_scale: float,
    nonnegative: bool,
    counts: ArrayLike | None = None,
) -> np.ndarray:
    """Return (n, d) estimates: each the MAP fit of all answers so far, anchored to its row of `anchors`.

    Estimate `j` minimises `sum_t c_t logloss(o_t, sigmoid(theta @ diffs_t)) + |theta -
    anchors_j|^2 / (2 prior_scale^2)`, subject to `theta >= 0` when `nonnegative`; `diffs` (T, d)
    are the answered pairs' `f_a - f_b`, `answers` (T,) their `o` and `counts` (T,) how much each
    answer counts (default 1 each; `PastelConfig.forget` discounts old ones). The objective is
    strictly convex, so the fit is unique (projected Newton, to a gradient of 1e-10); with no
    answers it returns the (clipped) anchors.
    """
    A = _estimates(anchors)
    d = A.shape[1]
    D = _features(diffs, "diffs", d)
    O = as_finite(answers, "answers", "(T,)", ndim=1)
    if len(O) != len(D) or not np.isin(O, ANSWERS).all():
        raise ValueError(
            f"need one answer in {ANSWERS} per row of diffs, got {len(O)} answers for {len(D)} rows"
        )
    lam = 1.0 / _positive(prior_scale, "prior_scale") ** 2
    out = np.maximum(A, 0.0) if nonnegative else A.copy()
    C = None if counts is None else as_finite(counts, "counts", "(T,)", ndim=1)
    if C is not None and (len(C) != len(D) or (C <= 0).any()):
        raise ValueError(f"need one positive count per row of diffs, got counts {C} for {len(D)} rows")
    if len(D):
        for j in range(len(A)):
            out[j] = _map_fit(out[j], A[j], D, O, lam, nonnegative, C)
    return out


def _map_fit(
    theta: np.ndarray,
    anchor: np.ndarray,
    D: np.ndarray,
    O: np.ndarray,
    lam: float,
    nonnegative: bool,
    C: np.ndarray | None = None,
) -> np.ndarray:
    """Projected Newton (Bertsekas 1982) on the anchored log-loss, from `theta` (answers counted `C`)."""

    def objective(th: np.ndarray) -> float:
        z = D @ th  # logloss(o, sigmoid(z)) = log(1 + e^z) - o z, without overflow
        loss = np.logaddexp(0.0, z) - O * z
        total = np.sum(loss) if C is None else C @ loss
        return float(total + 0.5 * lam * np.sum((th - anchor) ** 2))

    value = objective(theta)
    for _ in range(100):
        p = sigmoid(D @ theta)
        residual = p - O if C is None else C * (p - O)
        grad = D.T @ residual + lam * (theta - anchor)
        free = ~((theta <= 0.0) & (grad > 0.0)) if nonnegative else np.ones(len(theta), dtype=bool)
        if not free.any() or np.max(np.abs(grad[free])) < 1e-10:
            break
        curvature = p * (1.0 - p) if C is None else C * p * (1.0 - p)
        hess = (D[:, free] * curvature[:, None]).T @ D[:, free] + lam * np.eye(int(free.sum()))
        direction = np.zeros_like(theta)
        direction[free] = np.linalg.solve(hess, grad[free])
        step = 1.0
        while True:  # Armijo backtracking along the projected arc
            candidate = theta - step * direction
            if nonnegative:
                candidate = np.maximum(candidate, 0.0)
            new_value = objective(candidate)
            if new_value <= value - 1e-4 * grad @ (theta - candidate) or step < 1e-12:
                break
            step *= 0.5
        if new_value >= value and step < 1e-12:
            break
        if candidate.tobytes() == theta.tobytes():  # the same state: every later iteration repeats
            break
        theta, value = candidate, new_value
    return theta


def recommend(estimates: ArrayLike, F: ArrayLike, rng: np.random.Generator) -> int:
    """Return the row of `F` (m, d) with most votes; each estimate votes for its argmax row.

    Vote ties are broken uniformly at random with `rng`.
    """
    E = _estimates(estimates)
    F = _features(F, "F", E.shape[1])
    if F.shape[0] == 0:
        raise ValueError("F must have at least one row to recommend from, got shape (0, d)")
    votes = np.bincount(np.argmax(F @ E.T, axis=0), minlength=F.shape[0])
    return int(rng.choice(np.flatnonzero(votes == votes.max())))


def mean_estimate(estimates: ArrayLike) -> np.ndarray:
    """Return the (d,) mean of the (n, d) estimates."""
    return _estimates(estimates).mean(axis=0)


def estimate_spread(estimates: ArrayLike) -> np.ndarray:
    """Return the (d,) per-feature standard deviation of the (n, d) estimates."""
    return _estimates(estimates).std(axis=0)


def cosine_to(estimates: ArrayLike, theta: ArrayLike) -> np.ndarray | float:
    """Return the cosine similarity of each estimate (n, d) -> (n,), or of one (d,) -> (), to `theta`.

    A zero vector has cosine 0 to everything.
    """
    E = as_finite(estimates, "estimates", "(n, d) or (d,)")
    theta = as_finite(theta, "theta", "(d,)", ndim=1)
    if E.ndim not in (1, 2) or E.shape[-1] != theta.size:
        raise ValueError(f"estimates must have shape (n, {theta.size}) or ({theta.size},), got {E.shape}")
    norms = np.linalg.norm(E, axis=-1) * np.linalg.norm(theta)
    dots = E @ theta
    cos = np.divide(dots, norms, out=np.zeros_like(dots, dtype=float), where=norms > 0)
    return cos if E.ndim == 2 else float(cos)
