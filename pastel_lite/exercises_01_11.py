"""The checked exercises of notebooks 01 and 11.

01 tree policies and feature maps, 11 reproducing the paper. (Notebook 09's exercises need a person
at the widget or are about randomness, so they are open-ended and have no check.)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.exercise_checks import as_number, beta10_scores, close_to, equal_integer, register

"""The committed results that the notebook 11 exercises are checked against."""

EPISODES = 100
"""Episodes (from seed 0) of the rollouts that the notebook 01 exercises ask for."""


def _tree(answer: Any, what: str) -> Any:
    """`answer` if it is a `Leaf` or `Split`, else a TypeError saying it must be a tree."""
    from pastel_lite.trees import Leaf, Split

    if not isinstance(answer, (Leaf, Split)):
        raise TypeError(f"{what} must be a tree (a Leaf or a Split), got {type(answer).__name__}")
    return answer


# --- 01 tree policies and feature maps -----------------------------------------------------------


@register(
    "01.1",
    "a tuple (tree, mean_return): a depth-1 CartPole-v1 tree on the pole angle obs[2] that "
    "pushes the way the pole leans, and the mean of episode_returns(tree, CARTPOLE, 100, seed=0)",
    "Split(2, threshold, Leaf(0), Leaf(1)) with a threshold near 0: a pole leaning right (angle > 0) "
    "needs a push right (action 1); then average episode_returns(tree, CARTPOLE, 100, seed=0).",
)
def _angle_split(answer: Any) -> str | None:
    from pastel_lite.behaviour_pictures import THETA_LIMIT
    from pastel_lite.rollout import episode_returns
    from pastel_lite.trees import Leaf, Split, depth, validate

    if isinstance(answer, (Leaf, Split)):
        return "give the tree together with its mean return, as a tuple (tree, mean_return)."
    tree, mean_return = answer
    tree = validate(_tree(tree, "the tuple's first entry"), CARTPOLE)
    if depth(tree) != 1:
        return f"the tree has depth {depth(tree)}; a depth-1 tree is one Split with two Leaf children."
    if tree.feature != 2:
        return f"the tree splits on obs[{tree.feature}]; the pole angle is obs[2]."
    if not (isinstance(tree.left, Leaf) and isinstance(tree.right, Leaf)):
        return "both children of the split must be leaves."
    if (tree.left.action, tree.right.action) != (0, 1):
        return (
            f"its leaves push {tree.left.action} (angle <= threshold) and {tree.right.action} "
            "(angle above): push left (0) when the pole leans left and right (1) when it leans right."
        )
    if abs(tree.threshold) >= THETA_LIMIT:
        return (
            f"a threshold of {tree.threshold:g} rad is outside the angles an episode reaches "
            f"(+-{THETA_LIMIT:.3f} rad), so the tree always pushes one way."
        )
    reference = float(episode_returns(tree, CARTPOLE, EPISODES, seed=0).mean())
    what = f"the mean return of {tree!r} over {EPISODES} episodes"
    return close_to(mean_return, reference, what, rtol=1e-6)


@register(
    "01.3",
    "a tree: a PotholeWorld-v0 tree with steadiness 1 and the best return feature among such trees",
    "Steadiness 1 means no lane change at all, so the tree keeps one lane: compare the "
    "return feature of Leaf(0), Leaf(1) and Leaf(2) with features.feature_matrix.",
)
def _steady_best(answer: Any) -> str | None:
    from pastel_lite.features import FEATURE_NAMES, feature_matrix
    from pastel_lite.trees import Leaf, validate

    tree = validate(_tree(answer, "the answer"), POTHOLE)
    leaves = [Leaf(lane) for lane in range(3)]
    F = feature_matrix([tree, *leaves], POTHOLE, n_episodes=EPISODES, seed=0)
    names = FEATURE_NAMES[POTHOLE]
    steadiness, ret = F[0, names.index("steadiness")], F[0, names.index("return")]
    if not np.isclose(steadiness, 1.0):
        return f"its steadiness is {steadiness:.3f}: the tree changes lanes."
    best = float(F[1:, names.index("return")].max())
    if ret < best - 1e-9:
        return f"its return feature is {ret:.3f}; another steady tree earns more."
    return None


# --- 11 reproducing the paper --------------------------------------------------------------------


@register(
    "11.1",
    "an int: the theta_index of CartPole-v1's true preference with the lowest mean PASTEL "
    "score over its seeds (beta = 10 rows of runs.csv)",
    "Keep the rows with env CartPole-v1, method PASTEL and regime beta10; average score per "
    "theta_index; take the index of the smallest mean.",
)
def _hardest(answer: Any) -> str | None:
    if isinstance(answer, (str, tuple, list, np.ndarray)) and np.size(answer) != 1:
        return f"give the theta_index column's number (an int), not theta itself: got {answer!r}"
    means = {t: float(np.mean(s)) for t, s in beta10_scores()[(CARTPOLE, "PASTEL")].items()}
    hardest = min(means, key=means.get)
    problem = equal_integer(answer, hardest, "the theta_index")
    index = as_number(answer, "the theta_index")
    if problem and index in means:
        return f"{problem} Its mean PASTEL score is {means[int(index)]:.4f}; another is lower."
    if problem and index == round(index):
        return f"{problem} The theta_index column runs from {min(means)} to {max(means)}."
    return problem


def _medians(env_id: str) -> dict[str, float]:
    """Method -> median beta = 10 score over all of its runs (preferences x seeds) in `env_id`."""
    return {
        method: float(np.median([s for scores in by_theta.values() for s in scores]))
        for (env, method), by_theta in beta10_scores().items()
        if env == env_id
    }


@register(
    "11.2",
    "a dict {env_id: [method, ...]}: for CartPole-v1 and PotholeWorld-v0, every method ordered "
    "by its median beta = 10 score, highest first (tied methods in any order)",
    "Per env, take the median of score over all beta10 rows of a method (every preference and seed), "
    "then sort the methods by it, largest first.",
)
def _median_ranking(answer: Any) -> str | None:
    if not isinstance(answer, Mapping):
        return f"give a dict {{env_id: [methods, best first]}}, got {type(answer).__name__}"
    if set(answer) != {CARTPOLE, POTHOLE}:
        return f"the dict's keys must be {CARTPOLE!r} and {POTHOLE!r}, got {sorted(map(str, answer))}"
    for env_id in (CARTPOLE, POTHOLE):
        medians, ranking = _medians(env_id), list(answer[env_id])
        if sorted(map(str, ranking)) != sorted(medians) or len(ranking) != len(medians):
            return f"{env_id}: list each of the methods {sorted(medians)} once, got {ranking}"
        for above, below in zip(ranking, ranking[1:]):
            if medians[above] < medians[below] - 1e-12:
                return (
                    f"{env_id}: {above} (median {medians[above]:.4f}) is ranked above {below} "
                    f"(median {medians[below]:.4f})."
                )
    return None
