"""Paths into a tree: the subtree at a path, a copy with it replaced, the tests on the way there.

A path is a tuple of turns from the root, 0 for left and 1 for right (`()` is the root); the EA's
operators pick nodes by path and `reaches` says which observations arrive at one.
"""

from __future__ import annotations

import numpy as np

from pastel_lite.tree_values import Path, Split, Tree


def subtree_at(tree: Tree, path: Path) -> Tree:
    """Return the subtree at `path`."""
    for turn in path:
        if not isinstance(tree, Split):
            raise ValueError(f"path {path} runs past a leaf")
        tree = tree.left if turn == 0 else tree.right
    return tree


def replace_at(tree: Tree, path: Path, new: Tree) -> Tree:
    """Return a copy of `tree` with the subtree at `path` replaced by `new`."""
    if not path:
        return new
    if not isinstance(tree, Split):
        raise ValueError(f"path {path} runs past a leaf")
    if path[0] == 0:
        return Split(tree.feature, tree.threshold, replace_at(tree.left, path[1:], new), tree.right)
    return Split(tree.feature, tree.threshold, tree.left, replace_at(tree.right, path[1:], new))


def path_conditions(tree: Tree, path: Path) -> list[tuple[int, float, bool]]:
    """Return the tests on the way to `path` as `(feature, threshold, goes_left)` triples."""
    out = []
    for turn in path:
        if not isinstance(tree, Split):
            raise ValueError(f"path {path} runs past a leaf")
        out.append((tree.feature, tree.threshold, turn == 0))
        tree = tree.left if turn == 0 else tree.right
    return out


def reaches(tree: Tree, path: Path, obs: np.ndarray) -> np.ndarray:
    """Return a `(n,)` bool mask of the rows of `obs` (shape `(n, obs_dim)`) that reach `path`."""
    obs = np.asarray(obs, dtype=float)
    mask = np.ones(len(obs), dtype=bool)
    for feature, threshold, goes_left in path_conditions(tree, path):
        below = obs[:, feature] <= threshold
        mask &= below if goes_left else ~below
    return mask
