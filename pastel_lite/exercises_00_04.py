"""The checked exercises of notebooks 00-04.

00 start here, 02 Bradley-Terry users, 03 ensemble updates and query selection, 04 Pareto pruning.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.exercise_checks import (
    arrays_close,
    as_function,
    as_number,
    close_to,
    equal_integer,
    register,
)

# --- 00 start here -------------------------------------------------------------------------------


@register(
    "00.1",
    "a tuple (cartpole_queries, pothole_queries) of two ints",
    "PastelConfig().queries(env_id) gives T, the paper's query budget per env.",
)
def _queries(answer: Any) -> str | None:
    from pastel_lite.pastel import PastelConfig

    got = tuple(answer)
    if len(got) != 2:
        return f"give two numbers (CartPole-v1, PotholeWorld-v0), got {len(got)}"
    config = PastelConfig()
    return equal_integer(got[0], config.queries(CARTPOLE), "the CartPole-v1 budget") or equal_integer(
        got[1], config.queries(POTHOLE), "the PotholeWorld-v0 budget"
    )


@register(
    "00.2",
    "a float: the largest utility any CartPole tree can have for theta = (0, 1, 0, 0)",
    "The utility is theta @ f = the simplicity feature; which tree is simplest of all?",
)
def _simplest(answer: Any) -> str | None:
    from pastel_lite.features import simplicity
    from pastel_lite.trees import Leaf

    return close_to(answer, simplicity(Leaf(0), CARTPOLE), "the best utility")


# --- 02 Bradley-Terry users ----------------------------------------------------------------------


@register(
    "02.1",
    "a float: the utility gap v_a - v_b answered correctly 90 % of the time at beta = 10",
    "Solve sigmoid(beta * gap) = 0.9 for gap: the logit of 0.9 is ln(0.9 / 0.1).",
)
def _gap90(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    gap = as_number(answer, "the gap")
    p = float(prefer_probability(gap, 0.0, beta=10.0))
    return None if abs(p - 0.9) < 1e-3 else f"at that gap P(correct) = {p:.4f}, not 0.9."


@register(
    "02.2",
    "a float: the factor by which beta must be multiplied when theta is doubled",
    "Only beta * (v_a - v_b) matters, and doubling theta doubles every utility gap.",
)
def _rescale(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    theta, f_a, f_b = np.array([0.5, 0.25, 0.25, 0.0]), np.full(4, 0.9), np.full(4, 0.2)
    factor = as_number(answer, "the factor")
    if factor < 0:
        return "a negative beta would flip every answer."
    before = prefer_probability(theta @ f_a, theta @ f_b, beta=10.0)
    after = prefer_probability(2 * theta @ f_a, 2 * theta @ f_b, beta=10.0 * factor)
    return (
        None
        if np.isclose(before, after)
        else f"with beta x {factor:g} P(a) goes {before:.3f} -> {after:.3f}."
    )


@register(
    "02.3",
    "a float: the mean of user.answer(...) when beta = 0",
    "With beta = 0, sigmoid(0 * gap) is the same for every pair.",
)
def _coin(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    reference = float(prefer_probability(1.0, 0.0, beta=0.0))
    return close_to(answer, reference, "the mean answer", rtol=0, atol=0.02)


@register(
    "02.4",
    "a float: users.noise_beta for theta = (0, 1, 0, 0), population "
    "np.random.default_rng(0).random((40, 4)) and eps = 0.25",
    "beta = ln((1 - eps) / eps) / (v_best - v_worst), with v = population @ theta.",
)
def _simplicity_beta(answer: Any) -> str | None:
    from pastel_lite.users import noise_beta

    population = np.random.default_rng(0).random((40, 4))
    return close_to(answer, noise_beta(np.array([0.0, 1.0, 0.0, 0.0]), population, 0.25), "beta")


# --- 03 ensemble updates and query selection -----------------------------------------------------


def _probe(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed estimates (5, 4), candidate features (7, 4) and answered differences (6, 4) to test with."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(5, 4)), rng.random((7, 4)), rng.random((6, 4)) - rng.random((6, 4))


@register(
    "03.1",
    "a function grad(theta (d,), diff (d,), o) -> (d,) gradient of the log-likelihood",
    "d/dz [o log sigmoid(z) + (1 - o) log(1 - sigmoid(z))] = o - sigmoid(z); then the chain rule.",
)
def _gradient(answer: Any) -> str | None:
    from pastel_lite.estimates import update

    grad = as_function(answer, "grad")
    E, _, D = _probe()
    for theta, diff, o in zip(E, D, (1.0, 0.0, 0.5, 1.0, 0.0)):
        step = (
            update(theta[None], diff, np.zeros(4), o, alpha=1.0)[0] - theta
        )  # one Eq. 8 step = the gradient
        problem = arrays_close(grad(theta, diff, o), step, f"grad(theta, diff, o={o})")
        if problem:
            return problem
    return None


@register(
    "03.2",
    "a function disagreement(E (N, d), F (m, d)) -> (pairs,) in estimates.pair_scores's pair order",
    "For pair (i, k): np.var over the N estimates of sigmoid(E @ (F[i] - F[k])); pairs from np.triu_indices.",
)
def _committee(answer: Any) -> str | None:
    from pastel_lite.estimates import pair_scores
    from pastel_lite.users import sigmoid

    disagreement = as_function(answer, "disagreement")
    E, F, _ = _probe()
    pairs, _ = pair_scores(E, F, eta=1.0)
    reference = sigmoid((F[pairs[:, 0]] - F[pairs[:, 1]]) @ E.T).var(axis=1)
    return arrays_close(disagreement(E, F), reference, "disagreement(E, F)")


@register(
    "03.3",
    "a function newton_step(theta (d,), anchor (d,), D (T, d), O (T,), prior_scale) -> (d,)",
    "gradient g = D.T @ (sigmoid(D @ theta) - O) + (theta - anchor) / s**2, "
    "Hessian H = D.T @ diag(p(1-p)) @ D "
    "+ I / s**2; the step is theta - solve(H, g).",
)
def _newton(answer: Any) -> str | None:
    from pastel_lite.estimates import fit_estimates

    newton_step = as_function(answer, "newton_step")
    E, _, D = _probe()
    O, scale = np.array([1.0, 0.0, 1.0, 0.5, 1.0, 0.0]), 3.0
    reference = fit_estimates(E, D, O, scale, nonnegative=False)
    for anchor, want in zip(E, reference):
        theta = anchor.copy()
        for _ in range(30):  # Newton converges in a handful of steps on this strictly convex objective
            theta = np.asarray(newton_step(theta, anchor, D, O, scale), dtype=float)
        problem = arrays_close(theta, want, "30 of your Newton steps from the anchor", rtol=1e-6, atol=1e-8)
        if problem:
            return problem + " (fit_estimates(..., nonnegative=False) is the reference)"
    return None


# --- 04 Pareto pruning ---------------------------------------------------------------------------


@register(
    "04.1",
    "a float: the share of n Dirichlet points (each summing to 1) on the Pareto front",
    "If y dominates x then sum(y) > sum(x). What does that say when every sum is 1?",
)
def _simplex_front(answer: Any) -> str | None:
    from pastel_lite.pareto import pareto_front

    F = np.random.default_rng(0).dirichlet(np.ones(4), size=500)
    return close_to(answer, len(pareto_front(F)) / len(F), "the share")


@register(
    "04.2",
    "a tuple (theta (d,), F (2, d)): theta has a negative entry, F[1] dominates F[0], theta prefers F[0]",
    "In 2-D: F = [[0, 0], [1, 0]] and a theta whose first weight is negative.",
)
def _negative_theta(answer: Any) -> str | None:
    from pastel_lite.pareto import dominates

    theta, F = answer
    theta, F = np.asarray(theta, dtype=float), np.asarray(F, dtype=float)
    if theta.ndim != 1 or F.shape != (2, len(theta)):
        return f"need theta (d,) and F (2, d), got shapes {theta.shape} and {F.shape}"
    if not (theta < 0).any():
        return "theta has no negative entry."
    if not dominates(F[1], F[0]):
        return "F[1] does not dominate F[0]."
    return None if theta @ F[0] > theta @ F[1] else "theta does not prefer the dominated F[0]."


@register(
    "04.3",
    "a float: the factor by which front_by_hand's time grows when n doubles",
    "front_by_hand compares every tree with every other: how many comparisons for 2n trees?",
)
def _quadratic(answer: Any) -> str | None:
    return close_to(answer, 2.0**2, "the factor", rtol=0.25)
