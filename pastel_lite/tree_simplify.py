"""`simplify`: the same policy with unreachable branches dropped and same-leaf splits collapsed."""

from __future__ import annotations

import math

from pastel_lite.tree_values import Leaf, Split, Tree


def simplify(tree: Tree) -> Tree:
    """Return an equivalent tree: unreachable branches dropped, same-leaf splits collapsed.

    A split is unreachable on one side when an ancestor on the same feature already decides
    its test (e.g. `x <= 1` under `x <= 0`). `act` gives the same actions before and after.
    """
    return _simplify(tree, {})


def _simplify(tree: Tree, bounds: dict[int, tuple[float, float]]) -> Tree:
    # bounds[f] = (lo, hi): every observation reaching this node has lo < obs[f] <= hi.
    if isinstance(tree, Leaf):
        return tree
    lo, hi = bounds.get(tree.feature, (-math.inf, math.inf))
    if hi <= tree.threshold:
        return _simplify(tree.left, bounds)
    if lo >= tree.threshold:
        return _simplify(tree.right, bounds)
    left = _simplify(tree.left, {**bounds, tree.feature: (lo, tree.threshold)})
    right = _simplify(tree.right, {**bounds, tree.feature: (tree.threshold, hi)})
    if isinstance(left, Leaf) and left == right:
        return left
    if left is tree.left and right is tree.right:
        return tree  # unchanged: keep the node (and its remembered hash)
    return Split(tree.feature, tree.threshold, left, right)
