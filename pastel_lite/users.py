"""Simulated users: Bradley–Terry answers to "which of these two trees do you prefer?".

A user with preference weights `theta` gives tree features `f` the utility `v = theta @ f` and
prefers `a` to `b` with probability `sigmoid(beta * (v_a - v_b))` (paper Eq. 3). Large `beta`
means a consistent user, `beta = 0` a coin flipper, `beta = math.inf` a perfectly rational one.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite._numeric import as_finite, sigmoid

__all__ = ["SimulatedUser", "as_finite", "noise_beta", "prefer_probability", "sigmoid"]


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
