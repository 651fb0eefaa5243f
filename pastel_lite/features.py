"""Feature maps `f = m(tree, env)`: four numbers in [0, 1], larger is better (docs/DESIGN.md, "Features").

Return and behaviour features come from one batched rollout with common random numbers, so a
tree's features are deterministic given `seed` and `n_episodes`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pastel_lite.envs import CARTPOLE, ENV_IDS, MAX_DEPTH, env_info
from pastel_lite.pothole_solver import RETURN_BOTTOM, RETURN_TOP
from pastel_lite.rollout import Rollouts, rollout_trees
from pastel_lite.trees import Tree, features_used, n_leaves, split_features

__all__ = [
    "FEATURE_NAMES", "cart_focus", "coverage", "feature_matrix", "features_from_means",
    "features_from_rollouts", "return_score", "simplicity", "steadiness", "tree_features",
]  # fmt: skip

FEATURE_NAMES: dict[str, tuple[str, ...]] = {env_id: env_info(env_id).feature_names for env_id in ENV_IDS}
"""Each env's feature names (`EnvInfo.feature_names`)."""
CARTPOLE_MAX_RETURN = 500.0
"""CartPole-v1 pays 1 per step and truncates at 500 steps."""


def return_score(mean_return: np.ndarray, env_id: str) -> np.ndarray:
    """Return the mean return rescaled to [0, 1]: CartPole `/ 500`; PotholeWorld between bounds.

    PotholeWorld maps `RETURN_BOTTOM` (worst policy) to 0 and `RETURN_TOP` (optimum) to 1, clipped.

    >>> return_score(np.array([250.0, 600.0]), "CartPole-v1")
    array([0.5, 1. ])
    """
    mean_return = np.asarray(mean_return, dtype=float)
    if env_info(env_id).env_id == CARTPOLE:
        return np.clip(mean_return / CARTPOLE_MAX_RETURN, 0.0, 1.0)
    return np.clip((mean_return - RETURN_BOTTOM) / (RETURN_TOP - RETURN_BOTTOM), 0.0, 1.0)


def simplicity(tree: Tree, env_id: str) -> float:
    """Return `1 - (leaves - 1) / (2**max_depth - 1)`: 1 for a leaf, 0 for a full tree at the cap.

    >>> from pastel_lite.trees import Leaf, Split
    >>> simplicity(Leaf(0), "CartPole-v1")
    1.0
    >>> round(simplicity(Split(0, 0.0, Leaf(0), Leaf(1)), "CartPole-v1"), 4)  # 1 - 1/63
    0.9841
    """
    return 1.0 - (n_leaves(tree) - 1) / (2 ** MAX_DEPTH[env_info(env_id).env_id] - 1)


def cart_focus(tree: Tree) -> float:
    """Return the share of splits on cart position or velocity (features 0, 1); 0 for a leaf.

    >>> from pastel_lite.trees import Leaf, Split
    >>> cart_focus(Split(0, 0.0, Split(2, 0.0, Leaf(0), Leaf(1)), Leaf(1)))
    0.5
    """
    used = split_features(tree)
    return sum(f in (0, 1) for f in used) / len(used) if used else 0.0  # the count over the splits


def coverage(tree: Tree, obs_dim: int = 4) -> float:
    """Return the share of the `obs_dim` observation variables the tree splits on.

    >>> from pastel_lite.trees import Leaf, Split
    >>> coverage(Split(3, 0.0, Split(3, 1.0, Leaf(0), Leaf(1)), Leaf(1)))
    0.25
    """
    return len(features_used(tree)) / obs_dim


def steadiness(mean_lane_changes: np.ndarray) -> np.ndarray:
    """Return `1 / (1 + mean lane changes per episode)`: 1 for a tree that never changes lane.

    >>> steadiness(np.array([0.0, 1.0, 9.0]))
    array([1. , 0.5, 0.1])
    """
    return 1.0 / (1.0 + np.asarray(mean_lane_changes, dtype=float))


def features_from_means(
    trees: Sequence[Tree],
    env_id: str,
    mean_return: np.ndarray,
    mean_lane_changes: np.ndarray | None = None,
    slow_share: np.ndarray | None = None,
) -> np.ndarray:
    """Return `(m, 4)` features from per-tree means, each `(m,)`.

    PotholeWorld also needs `mean_lane_changes` (per episode) and `slow_share` (in [0, 1]).
    """
    info = env_info(env_id)
    m = len(trees)
    mean_return = np.asarray(mean_return, dtype=float)
    if mean_return.shape != (m,):
        raise ValueError(f"mean_return must have shape ({m},) for {m} trees, got {mean_return.shape}")
    structure = np.array([simplicity(t, env_id) for t in trees])
    if info.env_id == CARTPOLE:
        explain = [[cart_focus(t), coverage(t, info.obs_dim)] for t in trees]
        return np.column_stack([return_score(mean_return, env_id), structure, np.array(explain)])
    if mean_lane_changes is None or slow_share is None:
        raise ValueError(f"{env_id} features need mean_lane_changes and slow_share, one per tree")
    changes, slow = np.asarray(mean_lane_changes, float), np.asarray(slow_share, float)
    if changes.shape != (m,) or slow.shape != (m,):
        raise ValueError(
            f"mean_lane_changes and slow_share must have shape ({m},), got {changes.shape} and {slow.shape}"
        )
    return np.column_stack(
        [return_score(mean_return, env_id), structure, steadiness(changes), np.clip(slow, 0, 1)]
    )


def features_from_rollouts(trees: Sequence[Tree], rollouts: Rollouts, env_id: str) -> np.ndarray:
    """Return `(m, 4)` features of `trees` from their `rollouts` (row `k` belongs to tree `k`)."""
    if rollouts.returns.shape[0] != len(trees):
        m = rollouts.returns.shape[0]
        raise ValueError(f"rollouts hold {m} policies for {len(trees)} trees")
    mean_return = rollouts.returns.mean(axis=1)
    if env_info(env_id).env_id == CARTPOLE:
        return features_from_means(trees, env_id, mean_return)
    if rollouts.lane_changes is None or rollouts.lane_distance is None:
        raise ValueError(f"{env_id} rollouts must carry lane_changes and lane_distance")
    distance = rollouts.lane_distance
    slow = (distance[..., 1:].sum(axis=-1) / distance.sum(axis=-1)).mean(axis=1)
    return features_from_means(trees, env_id, mean_return, rollouts.lane_changes.mean(axis=1), slow)


def feature_matrix(trees: Sequence[Tree], env_id: str, n_episodes: int = 32, seed: int = 0) -> np.ndarray:
    """Return `(m, 4)` features of `trees` from one batched rollout of `n_episodes` each."""
    trees = list(trees)
    return features_from_rollouts(trees, rollout_trees(trees, env_id, n_episodes, seed), env_id)


def tree_features(tree: Tree, env_id: str, n_episodes: int = 32, seed: int = 0) -> np.ndarray:
    """Return the `(4,)` features of one tree, named by `FEATURE_NAMES[env_id]`."""
    return feature_matrix([tree], env_id, n_episodes, seed)[0]
