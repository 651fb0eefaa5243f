"""The checked exercises of notebooks 05-08.

05 oracles and VIPER, 06 evolving trees, 07 the PASTEL loop, 08 comparing methods.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np

from pastel_lite.envs import CARTPOLE, MAX_DEPTH, POTHOLE
from pastel_lite.exercise_checks import (
    arrays_close,
    as_function,
    beta10_scores,
    close_to,
    equal_integer,
    register,
)

"""The committed results that the notebook 08 exercises are checked against."""


# --- 05 oracles and VIPER ------------------------------------------------------------------------


@register(
    "05.1",
    "a function weights(q (n, actions)) -> (n,) VIPER state weights from Q-values",
    "VIPER weighs a state by how much the choice matters there: the best minus the worst Q-value.",
)
def _viper_weights(answer: Any) -> str | None:
    from pastel_lite.oracles import get_oracle
    from pastel_lite.viper import label

    weights = as_function(answer, "weights")
    oracle = get_oracle(POTHOLE)
    obs = np.linspace(0.0, 50.0, 11)[:, None]
    return arrays_close(weights(oracle.q_values(obs)), label(obs, oracle).weights, "weights(q)")


@register(
    "05.2",
    "a function agreement(tree, obs (n, obs_dim), oracle) -> float in [0, 1]",
    "trees.act(tree, obs) and oracle.act(obs) give one action per row; compare them.",
)
def _agreement(answer: Any) -> str | None:
    from pastel_lite.oracles import get_oracle
    from pastel_lite.trees import Leaf, Split, act

    agreement = as_function(answer, "agreement")
    oracle = get_oracle(POTHOLE)
    obs = np.linspace(0.0, 50.0, 101)[:, None]
    for tree in (Leaf(0), Leaf(1), Split(0, 25.0, Leaf(0), Leaf(2))):
        want = float(np.mean(act(tree, obs) == oracle.act(obs)))
        problem = close_to(agreement(tree, obs, oracle), want, f"agreement({tree!r}, ...)", rtol=0, atol=1e-9)
        if problem:
            return problem
    return None


# --- 06 evolving trees ---------------------------------------------------------------------------


def _first_stop(mean: float, config: Any) -> int:
    from pastel_lite.evaluate import should_stop

    n = np.arange(1, config.rho + 1)
    return int(n[should_stop(np.full(len(n), mean), n, config)][0])


@register(
    "06.1",
    "a tuple of two ints: the fewest episodes after which a tree with scaled mean return 0, "
    "and one with 1, may stop, under AdaptiveConfig(c=1.0)",
    "Evaluate evaluate.should_stop for n = 1 .. rho and take the first n where it is True.",
)
def _stops(answer: Any) -> str | None:
    from pastel_lite.evaluate import AdaptiveConfig

    got = tuple(answer)
    if len(got) != 2:
        return f"give two numbers (mean 0, mean 1), got {len(got)}"
    config = AdaptiveConfig(c=1.0)
    return equal_integer(got[0], _first_stop(0.0, config), "episodes for mean 0") or equal_integer(
        got[1], _first_stop(1.0, config), "episodes for mean 1"
    )


@register("06.2", "a float: the Eq. 9 bonus c sqrt(ln n / n) at n = 1 (default c)", "ln 1 = 0.")
def _bonus(answer: Any) -> str | None:
    from pastel_lite.evaluate import AdaptiveConfig

    return close_to(answer, AdaptiveConfig().c * math.sqrt(math.log(1) / 1), "the bonus", atol=1e-9)


@register(
    "06.3",
    "an int: the most leaves a PotholeWorld-v0 tree may have within the depth cap",
    "A full binary tree with `cap` levels of splits; envs.MAX_DEPTH holds the cap.",
)
def _max_leaves(answer: Any) -> str | None:
    return equal_integer(answer, 2 ** MAX_DEPTH[POTHOLE], "the number of leaves")


# --- 07 the PASTEL loop --------------------------------------------------------------------------


def _particles_probe() -> tuple[Any, np.ndarray, np.ndarray]:
    from pastel_lite.posterior import draw_particles, normalise

    rng = np.random.default_rng(4)
    particles = draw_particles(200, 4, rng, scales=(1.0, 10.0))  # no answer certain: H(p) needs no clipping
    return particles, normalise(rng.normal(size=200)), rng.random((9, 4)) - rng.random((9, 4))


@register(
    "07.1",
    "a float: the most information (nats) one answer of two options can carry",
    "H(E p) - E H(p) is largest when E p = 1/2 and every particle is certain.",
)
def _max_information(answer: Any) -> str | None:
    from pastel_lite.posterior import Particles, answer_information

    certain = Particles(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1e4, 1e4]))
    best = float(answer_information(certain, np.array([0.5, 0.5]), np.array([[1.0, -1.0]]))[0])
    return close_to(answer, best, "the information", rtol=1e-4)


@register(
    "07.2",
    "a function information(p (pairs, P), w (P,)) -> (pairs,) mutual information in nats",
    "Binary entropy H(q) = -q ln q - (1 - q) ln(1 - q); return H(p @ w) - H(p) @ w.",
)
def _bald(answer: Any) -> str | None:
    from pastel_lite.posterior import answer_information
    from pastel_lite.users import sigmoid

    information = as_function(answer, "information")
    particles, w, D = _particles_probe()
    p = sigmoid(D @ particles.thetas.T)
    return arrays_close(
        information(p, w),
        answer_information(particles, w, D, top=len(w)),
        "information(p, w)",
        rtol=1e-6,
        atol=1e-9,
    )


@register(
    "07.3",
    "a function scores(F (m, d), thetas (P, d), w (P,)) -> (m,) expected normalised scores",
    "Per particle: V = F @ theta, U = (V - V.min()) / (V.max() - V.min()); then average U with w.",
)
def _expected(answer: Any) -> str | None:
    from pastel_lite.posterior import expected_scores

    scores = as_function(answer, "scores")
    particles, w, _ = _particles_probe()
    F = np.random.default_rng(5).random((12, 4))
    return arrays_close(
        scores(F, particles.thetas, w), expected_scores(particles, w, F, top=len(w)), "scores(F, thetas, w)"
    )


# --- 08 comparing methods ------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _mean_by_theta() -> dict[tuple[str, str], dict[int, float]]:
    """(env, method) -> {theta_index: mean score over seeds} for the beta = 10 rows of runs.csv."""
    return {key: {t: float(np.mean(s)) for t, s in by.items()} for key, by in beta10_scores().items()}


def _wins(env_id: str, method: str, other: str) -> int:
    a, b = _mean_by_theta()[(env_id, method)], _mean_by_theta()[(env_id, other)]
    return sum(a[t] > b[t] for t in a)


@register(
    "08.1",
    "an int: on how many of CartPole-v1's true preferences PASTEL's mean score beats RDPS's",
    "Group the beta10 rows by (method, theta_index), average the score over seeds, compare per theta.",
)
def _beats_rdps(answer: Any) -> str | None:
    return equal_integer(answer, _wins(CARTPOLE, "PASTEL", "RDPS"), "the count")


@register(
    "08.2",
    "a str: the PASTEL variant (ablation) with the lowest mean score on CartPole-v1",
    "Average the beta10 score of every method starting with 'PASTEL-' over all its CartPole rows.",
)
def _worst_ablation(answer: Any) -> str | None:
    if not isinstance(answer, str):
        return f"give the method's name as a string, e.g. 'PASTEL-DTEA', got {answer!r}"
    means = {
        m: np.mean(list(by.values()))
        for (e, m), by in _mean_by_theta().items()
        if e == CARTPOLE and m.startswith("PASTEL-")
    }
    if answer not in means:
        return f"{answer!r} is not one of the ablations {sorted(means)}"
    worst = min(means, key=means.get)
    return None if answer == worst else f"{answer} averages {means[answer]:.4f}; another one is lower."


@register(
    "08.3",
    "an int: on how many of CartPole-v1's true preferences PASTEL-PFF's mean score beats PASTEL's",
    "As in 08.1, with PASTEL-PFF against PASTEL.",
)
def _pff_wins(answer: Any) -> str | None:
    return equal_integer(answer, _wins(CARTPOLE, "PASTEL-PFF", "PASTEL"), "the count")
