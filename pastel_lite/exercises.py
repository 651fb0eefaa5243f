"""Checked exercises for the notebooks: `check("02.1", answer)` says right, or what is wrong and a hint.

Every exercise with an answer is registered in `EXERCISES` under its key `"NN.k"` (notebook NN,
exercise k). Its checker computes the reference answer from the library, never from a typed
constant, and returns `None` when the answer is right or a sentence saying what is wrong.
`check` never raises on a wrong answer: a wrong value, type or shape, or an unknown key, gives a
message (and `False`). Open-ended exercises have no key; the notebooks say "open-ended: no check".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from pastel_lite.data_files import shipped
from pastel_lite.envs import CARTPOLE, MAX_DEPTH, POTHOLE

RESULTS = shipped("results", "runs.csv")
"""The committed results that the notebook 08 exercises are checked against."""


@dataclass(frozen=True)
class Exercise:
    """One checked exercise: what the answer is, a checker and a hint shown with a wrong answer."""

    key: str
    expects: str
    """What kind of answer the checker wants, e.g. "a float" or "a function f(p, w) -> (pairs,)"."""
    checker: Callable[[Any], str | None]
    """Returns None for a right answer, else what is wrong (may raise on a wrong type: `check` catches)."""
    hint: str


EXERCISES: dict[str, Exercise] = {}
"""Key `"NN.k"` -> its exercise."""


def _register(key: str, expects: str, hint: str) -> Callable[[Callable[[Any], str | None]], Callable]:
    def add(checker: Callable[[Any], str | None]) -> Callable[[Any], str | None]:
        EXERCISES[key] = Exercise(key, expects, checker, hint)
        return checker
    return add


def check(key: str, answer: Any) -> bool:
    """Print whether `answer` solves exercise `key` (or what is wrong, with a hint); return True if right."""
    exercise = EXERCISES.get(key)
    if exercise is None:
        print(f"{key!r} is not a checked exercise; known keys: {', '.join(sorted(EXERCISES))}")
        return False
    try:
        problem = exercise.checker(answer)
    except Exception as error:  # a wrong type or shape: say so, never raise
        problem = f"could not check it ({type(error).__name__}: {error}); expected {exercise.expects}"
    if problem is None:
        print(f"{key}: right.")
        return True
    print(f"{key}: not yet. {problem}\n  hint: {exercise.hint}")
    return False


# --- shared helpers ------------------------------------------------------------------------------

def _float(answer: Any, what: str) -> float:
    """`answer` as a finite float, or a ValueError saying it is not one number."""
    if isinstance(answer, (bool, np.bool_)) or isinstance(answer, str):
        raise TypeError(f"{what} must be a number, got {answer!r}")
    value = np.asarray(answer, dtype=float)
    if value.size != 1:
        raise ValueError(f"{what} must be one number, got shape {value.shape}")
    value = float(value.reshape(()))
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value}")
    return value


def _close(answer: Any, reference: float, what: str, rtol: float = 1e-3, atol: float = 1e-6) -> str | None:
    value = _float(answer, what)
    if math.isclose(value, reference, rel_tol=rtol, abs_tol=atol):
        return None
    return f"{what} is {value:.6g}, which is not it."


def _integer(answer: Any, reference: int, what: str) -> str | None:
    value = _float(answer, what)
    if value != round(value):
        return f"{what} must be a whole number, got {value}"
    return None if int(value) == reference else f"{what} is {int(value)}, which is not it."


def _arrays_close(got: Any, reference: np.ndarray, what: str, rtol: float = 1e-6, atol: float = 1e-9) -> str | None:
    got = np.asarray(got, dtype=float)
    if got.shape != reference.shape:
        return f"{what} has shape {got.shape}, expected {reference.shape}"
    if np.allclose(got, reference, rtol=rtol, atol=atol):
        return None
    worst = int(np.argmax(np.abs(got - reference).ravel()))
    return f"{what} differs from the reference, most at entry {worst}: {got.ravel()[worst]:.6g}"


def _function(answer: Any, what: str) -> Callable:
    if not callable(answer):
        raise TypeError(f"{what} must be a function, got {type(answer).__name__}")
    return answer


# --- 00 start here -------------------------------------------------------------------------------

@_register("00.1", "a tuple (cartpole_queries, pothole_queries) of two ints",
           "PastelConfig().queries(env_id) gives T, the paper's query budget per env.")
def _queries(answer: Any) -> str | None:
    from pastel_lite.pastel import PastelConfig

    got = tuple(answer)
    if len(got) != 2:
        return f"give two numbers (CartPole-v1, PotholeWorld-v0), got {len(got)}"
    config = PastelConfig()
    return (_integer(got[0], config.queries(CARTPOLE), "the CartPole-v1 budget")
            or _integer(got[1], config.queries(POTHOLE), "the PotholeWorld-v0 budget"))


@_register("00.2", "a float: the largest utility any CartPole tree can have for theta = (0, 1, 0, 0)",
           "The utility is theta @ f = the simplicity feature; which tree is simplest of all?")
def _simplest(answer: Any) -> str | None:
    from pastel_lite.features import simplicity
    from pastel_lite.trees import Leaf

    return _close(answer, simplicity(Leaf(0), CARTPOLE), "the best utility")


# --- 02 Bradley-Terry users ----------------------------------------------------------------------

@_register("02.1", "a float: the utility gap v_a - v_b answered correctly 90 % of the time at beta = 10",
           "Solve sigmoid(beta * gap) = 0.9 for gap: the logit of 0.9 is ln(0.9 / 0.1).")
def _gap90(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    gap = _float(answer, "the gap")
    p = float(prefer_probability(gap, 0.0, beta=10.0))
    return None if abs(p - 0.9) < 1e-3 else f"at that gap P(correct) = {p:.4f}, not 0.9."


@_register("02.2", "a float: the factor by which beta must be multiplied when theta is doubled",
           "Only beta * (v_a - v_b) matters, and doubling theta doubles every utility gap.")
def _rescale(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    theta, f_a, f_b = np.array([0.5, 0.25, 0.25, 0.0]), np.full(4, 0.9), np.full(4, 0.2)
    factor = _float(answer, "the factor")
    if factor < 0:
        return "a negative beta would flip every answer."
    before = prefer_probability(theta @ f_a, theta @ f_b, beta=10.0)
    after = prefer_probability(2 * theta @ f_a, 2 * theta @ f_b, beta=10.0 * factor)
    return None if np.isclose(before, after) else f"with beta x {factor:g} P(a) goes {before:.3f} -> {after:.3f}."


@_register("02.3", "a float: the mean of user.answer(...) when beta = 0",
           "With beta = 0, sigmoid(0 * gap) is the same for every pair.")
def _coin(answer: Any) -> str | None:
    from pastel_lite.users import prefer_probability

    return _close(answer, float(prefer_probability(1.0, 0.0, beta=0.0)), "the mean answer", rtol=0, atol=0.02)


@_register("02.4", "a float: users.noise_beta for theta = (0, 1, 0, 0), population "
           "np.random.default_rng(0).random((40, 4)) and eps = 0.25",
           "beta = ln((1 - eps) / eps) / (v_best - v_worst), with v = population @ theta.")
def _simplicity_beta(answer: Any) -> str | None:
    from pastel_lite.users import noise_beta

    population = np.random.default_rng(0).random((40, 4))
    return _close(answer, noise_beta(np.array([0.0, 1.0, 0.0, 0.0]), population, 0.25), "beta")


# --- 03 ensemble updates and query selection -----------------------------------------------------

def _probe(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fixed estimates (5, 4), candidate features (7, 4) and answered differences (6, 4) to test with."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, size=(5, 4)), rng.random((7, 4)), rng.random((6, 4)) - rng.random((6, 4))


@_register("03.1", "a function grad(theta (d,), diff (d,), o) -> (d,) gradient of the log-likelihood",
           "d/dz [o log sigmoid(z) + (1 - o) log(1 - sigmoid(z))] = o - sigmoid(z); then the chain rule.")
def _gradient(answer: Any) -> str | None:
    from pastel_lite.estimates import update

    grad = _function(answer, "grad")
    E, _, D = _probe()
    for theta, diff, o in zip(E, D, (1.0, 0.0, 0.5, 1.0, 0.0)):
        step = update(theta[None], diff, np.zeros(4), o, alpha=1.0)[0] - theta  # one Eq. 8 step = the gradient
        problem = _arrays_close(grad(theta, diff, o), step, f"grad(theta, diff, o={o})")
        if problem:
            return problem
    return None


@_register("03.2", "a function disagreement(E (N, d), F (m, d)) -> (pairs,) in estimates.pair_scores's pair order",
           "For pair (i, k): np.var over the N estimates of sigmoid(E @ (F[i] - F[k])); pairs from np.triu_indices.")
def _committee(answer: Any) -> str | None:
    from pastel_lite.estimates import pair_scores
    from pastel_lite.users import sigmoid

    disagreement = _function(answer, "disagreement")
    E, F, _ = _probe()
    pairs, _ = pair_scores(E, F, eta=1.0)
    reference = sigmoid((F[pairs[:, 0]] - F[pairs[:, 1]]) @ E.T).var(axis=1)
    return _arrays_close(disagreement(E, F), reference, "disagreement(E, F)")


@_register("03.3", "a function newton_step(theta (d,), anchor (d,), D (T, d), O (T,), prior_scale) -> (d,)",
           "gradient g = D.T @ (sigmoid(D @ theta) - O) + (theta - anchor) / s**2, Hessian H = D.T @ diag(p(1-p)) @ D "
           "+ I / s**2; the step is theta - solve(H, g).")
def _newton(answer: Any) -> str | None:
    from pastel_lite.estimates import fit_estimates

    newton_step = _function(answer, "newton_step")
    E, _, D = _probe()
    O, scale = np.array([1.0, 0.0, 1.0, 0.5, 1.0, 0.0]), 3.0
    reference = fit_estimates(E, D, O, scale, nonnegative=False)
    for anchor, want in zip(E, reference):
        theta = anchor.copy()
        for _ in range(30):  # Newton converges in a handful of steps on this strictly convex objective
            theta = np.asarray(newton_step(theta, anchor, D, O, scale), dtype=float)
        problem = _arrays_close(theta, want, "30 of your Newton steps from the anchor", rtol=1e-6, atol=1e-8)
        if problem:
            return problem + " (fit_estimates(..., nonnegative=False) is the reference)"
    return None


# --- 04 Pareto pruning ---------------------------------------------------------------------------

@_register("04.1", "a float: the share of n Dirichlet points (each summing to 1) on the Pareto front",
           "If y dominates x then sum(y) > sum(x). What does that say when every sum is 1?")
def _simplex_front(answer: Any) -> str | None:
    from pastel_lite.pareto import pareto_front

    F = np.random.default_rng(0).dirichlet(np.ones(4), size=500)
    return _close(answer, len(pareto_front(F)) / len(F), "the share")


@_register("04.2", "a tuple (theta (d,), F (2, d)): theta has a negative entry, F[1] dominates F[0], theta prefers F[0]",
           "In 2-D: F = [[0, 0], [1, 0]] and a theta whose first weight is negative.")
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


@_register("04.3", "a float: the factor by which front_by_hand's time grows when n doubles",
           "front_by_hand compares every tree with every other: how many comparisons for 2n trees?")
def _quadratic(answer: Any) -> str | None:
    return _close(answer, 2.0 ** 2, "the factor", rtol=0.25)


# --- 05 oracles and VIPER ------------------------------------------------------------------------

@_register("05.1", "a function weights(q (n, actions)) -> (n,) VIPER state weights from Q-values",
           "VIPER weighs a state by how much the choice matters there: the best minus the worst Q-value.")
def _viper_weights(answer: Any) -> str | None:
    from pastel_lite.oracles import get_oracle
    from pastel_lite.viper import label

    weights = _function(answer, "weights")
    oracle = get_oracle(POTHOLE)
    obs = np.linspace(0.0, 50.0, 11)[:, None]
    return _arrays_close(weights(oracle.q_values(obs)), label(obs, oracle).weights, "weights(q)")


@_register("05.2", "a function agreement(tree, obs (n, obs_dim), oracle) -> float in [0, 1]",
           "trees.act(tree, obs) and oracle.act(obs) give one action per row; compare them.")
def _agreement(answer: Any) -> str | None:
    from pastel_lite.oracles import get_oracle
    from pastel_lite.trees import Leaf, Split, act

    agreement = _function(answer, "agreement")
    oracle = get_oracle(POTHOLE)
    obs = np.linspace(0.0, 50.0, 101)[:, None]
    for tree in (Leaf(0), Leaf(1), Split(0, 25.0, Leaf(0), Leaf(2))):
        want = float(np.mean(act(tree, obs) == oracle.act(obs)))
        problem = _close(agreement(tree, obs, oracle), want, f"agreement({tree!r}, ...)", rtol=0, atol=1e-9)
        if problem:
            return problem
    return None


# --- 06 evolving trees ---------------------------------------------------------------------------

def _first_stop(mean: float, config: Any) -> int:
    from pastel_lite.evaluate import should_stop

    n = np.arange(1, config.rho + 1)
    return int(n[should_stop(np.full(len(n), mean), n, config)][0])


@_register("06.1", "a tuple of two ints: the fewest episodes after which a tree with scaled mean return 0, "
           "and one with 1, may stop, under AdaptiveConfig(c=1.0)",
           "Evaluate evaluate.should_stop for n = 1 .. rho and take the first n where it is True.")
def _stops(answer: Any) -> str | None:
    from pastel_lite.evaluate import AdaptiveConfig

    got = tuple(answer)
    if len(got) != 2:
        return f"give two numbers (mean 0, mean 1), got {len(got)}"
    config = AdaptiveConfig(c=1.0)
    return (_integer(got[0], _first_stop(0.0, config), "episodes for mean 0")
            or _integer(got[1], _first_stop(1.0, config), "episodes for mean 1"))


@_register("06.2", "a float: the Eq. 9 bonus c sqrt(ln n / n) at n = 1 (default c)",
           "ln 1 = 0.")
def _bonus(answer: Any) -> str | None:
    from pastel_lite.evaluate import AdaptiveConfig

    return _close(answer, AdaptiveConfig().c * math.sqrt(math.log(1) / 1), "the bonus", atol=1e-9)


@_register("06.3", "an int: the most leaves a PotholeWorld-v0 tree may have within the depth cap",
           "A full binary tree with `cap` levels of splits; envs.MAX_DEPTH holds the cap.")
def _max_leaves(answer: Any) -> str | None:
    return _integer(answer, 2 ** MAX_DEPTH[POTHOLE], "the number of leaves")


# --- 07 the PASTEL loop --------------------------------------------------------------------------

def _particles_probe() -> tuple[Any, np.ndarray, np.ndarray]:
    from pastel_lite.posterior import draw_particles, normalise

    rng = np.random.default_rng(4)
    particles = draw_particles(200, 4, rng, scales=(1.0, 10.0))  # no answer certain: H(p) needs no clipping
    return particles, normalise(rng.normal(size=200)), rng.random((9, 4)) - rng.random((9, 4))


@_register("07.1", "a float: the most information (nats) one answer of two options can carry",
           "H(E p) - E H(p) is largest when E p = 1/2 and every particle is certain.")
def _max_information(answer: Any) -> str | None:
    from pastel_lite.posterior import Particles, answer_information

    certain = Particles(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1e4, 1e4]))
    best = float(answer_information(certain, np.array([0.5, 0.5]), np.array([[1.0, -1.0]]))[0])
    return _close(answer, best, "the information", rtol=1e-4)


@_register("07.2", "a function information(p (pairs, P), w (P,)) -> (pairs,) mutual information in nats",
           "Binary entropy H(q) = -q ln q - (1 - q) ln(1 - q); return H(p @ w) - H(p) @ w.")
def _bald(answer: Any) -> str | None:
    from pastel_lite.posterior import answer_information
    from pastel_lite.users import sigmoid

    information = _function(answer, "information")
    particles, w, D = _particles_probe()
    p = sigmoid(D @ particles.thetas.T)
    return _arrays_close(information(p, w), answer_information(particles, w, D, top=len(w)),
                         "information(p, w)", rtol=1e-6, atol=1e-9)


@_register("07.3", "a function scores(F (m, d), thetas (P, d), w (P,)) -> (m,) expected normalised scores",
           "Per particle: V = F @ theta, U = (V - V.min()) / (V.max() - V.min()); then average U with w.")
def _expected(answer: Any) -> str | None:
    from pastel_lite.posterior import expected_scores

    scores = _function(answer, "scores")
    particles, w, _ = _particles_probe()
    F = np.random.default_rng(5).random((12, 4))
    return _arrays_close(scores(F, particles.thetas, w), expected_scores(particles, w, F, top=len(w)),
                         "scores(F, thetas, w)")


# --- 08 comparing methods ------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _mean_by_theta() -> dict[tuple[str, str], dict[int, float]]:
    """(env, method) -> {theta_index: mean score over seeds} for the beta = 10 rows of runs.csv."""
    from pastel_lite.experiments import read_rows

    groups: dict[tuple[str, str], dict[int, list[float]]] = {}
    for row in read_rows(RESULTS):
        if row["regime"] == "beta10":
            cell = groups.setdefault((row["env"], row["method"]), {})
            cell.setdefault(int(row["theta_index"]), []).append(float(row["score"]))
    return {key: {t: float(np.mean(s)) for t, s in by.items()} for key, by in groups.items()}


def _wins(env_id: str, method: str, other: str) -> int:
    a, b = _mean_by_theta()[(env_id, method)], _mean_by_theta()[(env_id, other)]
    return sum(a[t] > b[t] for t in a)


@_register("08.1", "an int: on how many of CartPole-v1's true preferences PASTEL's mean score beats RDPS's",
           "Group the beta10 rows by (method, theta_index), average the score over seeds, compare per theta.")
def _beats_rdps(answer: Any) -> str | None:
    return _integer(answer, _wins(CARTPOLE, "PASTEL", "RDPS"), "the count")


@_register("08.2", "a str: the PASTEL variant (ablation) with the lowest mean score on CartPole-v1",
           "Average the beta10 score of every method starting with 'PASTEL-' over all its CartPole rows.")
def _worst_ablation(answer: Any) -> str | None:
    if not isinstance(answer, str):
        return f"give the method's name as a string, e.g. 'PASTEL-DTEA', got {answer!r}"
    means = {m: np.mean(list(by.values())) for (e, m), by in _mean_by_theta().items()
             if e == CARTPOLE and m.startswith("PASTEL-")}
    if answer not in means:
        return f"{answer!r} is not one of the ablations {sorted(means)}"
    worst = min(means, key=means.get)
    return None if answer == worst else f"{answer} averages {means[answer]:.4f}; another one is lower."


@_register("08.3", "an int: on how many of CartPole-v1's true preferences PASTEL-PFF's mean score beats PASTEL's",
           "As in 08.1, with PASTEL-PFF against PASTEL.")
def _pff_wins(answer: Any) -> str | None:
    return _integer(answer, _wins(CARTPOLE, "PASTEL-PFF", "PASTEL"), "the count")
