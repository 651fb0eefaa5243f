"""`validate`: is a tree a policy for an env (node types, feature and action ranges, depth cap)?

Each problem raises a `ValueError` naming the node by its path and saying what the env allows
(`node at path (0,): tree uses feature 7 but CartPole-v1 observations have 4 (...)`).
"""

from __future__ import annotations

import math

import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.tree_values import Leaf, Split, Tree, depth, nodes


def validate(tree: Tree, env_id: str, max_depth: int | None = None) -> Tree:
    """Return `tree` unchanged if it is a valid policy for `env_id`, else raise `ValueError`.

    Checks node types, feature indices, finite thresholds, actions in range, and depth at most
    `max_depth` (default: the env's cap).
    """
    info = env_info(env_id)
    cap = info.max_depth if max_depth is None else max_depth
    if _plainly_valid(tree, info.n_actions, info.obs_dim, cap):
        return tree
    for path, node in nodes(tree):
        where = f"node at path {path}" if path else "the root"
        if isinstance(node, Leaf):
            if isinstance(node.action, bool) or not isinstance(node.action, (int, np.integer)):
                raise ValueError(f"{where}: action must be an int, got {node.action!r}")
            if not 0 <= node.action < info.n_actions:
                raise ValueError(
                    f"{where}: action {node.action} is out of range; {env_id} has "
                    f"{info.n_actions} actions ({', '.join(info.action_names)})"
                )
        elif isinstance(node, Split):
            if isinstance(node.feature, bool) or not isinstance(node.feature, (int, np.integer)):
                raise ValueError(f"{where}: feature must be an int, got {node.feature!r}")
            if not 0 <= node.feature < info.obs_dim:
                raise ValueError(
                    f"{where}: tree uses feature {node.feature} but {env_id} observations have "
                    f"{info.obs_dim} ({', '.join(info.obs_names)})"
                )
            if isinstance(node.threshold, bool) or not isinstance(
                node.threshold, (int, float, np.integer, np.floating)
            ):
                raise ValueError(f"{where}: threshold must be a number, got {node.threshold!r}")
            if not math.isfinite(node.threshold):
                raise ValueError(f"{where}: threshold must be finite, got {node.threshold!r}")
        else:
            raise ValueError(f"{where}: expected Leaf or Split, got {type(node).__name__}")
    d = depth(tree)
    if d > cap:
        raise ValueError(f"tree has depth {d}, above the cap of {cap} for {env_id}")
    return tree


def _plainly_valid(tree: Tree, n_actions: int, obs_dim: int, cap: int) -> bool:
    """True if every node has plain int / finite float fields in range and the depth is within
    `cap`: `validate`'s checks in one pass, for the common case (anything else takes the long way)."""

    def height(node: Tree) -> int:  # -1: not plainly valid
        if type(node) is Leaf:
            return 0 if type(node.action) is int and 0 <= node.action < n_actions else -1
        if type(node) is not Split or type(node.feature) is not int or not 0 <= node.feature < obs_dim:
            return -1
        if type(node.threshold) is not float or not math.isfinite(node.threshold):
            return -1
        left = height(node.left)
        right = height(node.right) if left >= 0 else -1
        return -1 if right < 0 else 1 + max(left, right)

    h = height(tree)
    return 0 <= h <= cap
