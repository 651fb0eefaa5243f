"""Acting: the actions a tree takes on a batch of observations, and trees compiled for it.

`act_plain` is the plain descent, one row at a time from the root: what a tree *means*.
`compile_trees` flattens trees into one `TreeTable` (tree_table), the fast path of every rollout,
and `act` acts through it; both must equal `act_plain` row for row (tests/test_trees.py).
Compiling checks each node's fields and names the offending node in its `ValueError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from pastel_lite.tree_table import TreeTable
from pastel_lite.tree_values import MAX_INDEX, Leaf, Split, Tree, depth, nodes


def _where(tree: Tree, i: int) -> str:
    """Name node `i` (in preorder, as `_flat` numbers them) of `tree` for an error message."""
    path = next(p for k, (p, _) in enumerate(nodes(tree)) if k == i)
    return f"node at path {path}" if path else "the root"


def _node_index(value: object, what: str, tree: Tree, i: int) -> int:
    """Return `value` as a non-negative int, or raise `ValueError` naming node `i` of `tree`."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < MAX_INDEX:
        return int(value)
    hint = "an index into the env's actions" if what == "action" else "a column of obs"
    shown = repr(value) if len(repr(value)) <= 60 else f"{repr(value)[:60]}..."
    raise ValueError(
        f"{_where(tree, i)}: {what} must be a non-negative int below 2**31 ({hint}), got {shown}"
    )


def _node_threshold(value: object, tree: Tree, i: int) -> float:
    """Return `value` as a float, or raise `ValueError` naming node `i` of `tree` (no number, NaN)."""
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if number and value == value:
        try:
            return float(value)
        except OverflowError:
            raise ValueError(f"{_where(tree, i)}: threshold is an integer too large for a float") from None
    shown = repr(value) if len(repr(value)) <= 60 else f"{repr(value)[:60]}..."
    raise ValueError(f"{_where(tree, i)}: threshold must be a number (not NaN), got {shown}")


@lru_cache(maxsize=1 << 14)
def _flat(tree: Tree) -> tuple[np.ndarray, ...]:
    """One tree's node table (feature, threshold, left, right, action; depth-first, root 0) and
    depth, remembered: the EA compiles the same trees again in every round and generation."""
    feature: list[int] = []
    threshold: list[float] = []
    left: list[int] = []
    right: list[int] = []
    action: list[int] = []

    def add(node: Tree) -> int:
        i = len(feature)
        feature.append(-1)
        threshold.append(0.0)
        left.append(i)
        right.append(i)
        if isinstance(node, Leaf):
            a = node.action
            action.append(a if type(a) is int and 0 <= a < MAX_INDEX else _node_index(a, "action", tree, i))
            return i
        if not isinstance(node, Split):
            raise ValueError(f"{_where(tree, i)}: expected Leaf or Split, got {type(node).__name__}")
        action.append(-1)
        f, t = node.feature, node.threshold  # plain values pass two type tests; the rest is checked
        feature[i] = f if type(f) is int and 0 <= f < MAX_INDEX else _node_index(f, "feature", tree, i)
        threshold[i] = t if type(t) is float and t == t else _node_threshold(t, tree, i)
        left[i] = add(node.left)
        right[i] = add(node.right)
        return i

    add(tree)
    arrays = (
        np.array(feature, dtype=np.int64),
        np.array(threshold, dtype=float),
        np.array(left, dtype=np.int64),
        np.array(right, dtype=np.int64),
        np.array(action, dtype=np.int64),
        np.array(depth(tree)),
    )
    for a in arrays:
        a.setflags(write=False)
    return arrays


def compile_trees(trees: Sequence[Tree]) -> TreeTable:
    """Flatten `trees` into one `TreeTable` (tree `k` is row `k` of `roots`)."""
    parts = [_flat(t) for t in trees]
    sizes = np.array([len(p[0]) for p in parts], dtype=np.int64)
    roots = np.cumsum(sizes) - sizes  # each tree's nodes follow the previous tree's
    shift = np.repeat(roots, sizes)

    def column(j: int, dtype: type) -> np.ndarray:
        return np.concatenate([p[j] for p in parts]) if parts else np.zeros(0, dtype=dtype)

    depths = np.array([int(p[5]) for p in parts], dtype=np.int64)
    return TreeTable(
        feature=column(0, np.int64),
        threshold=column(1, float),
        left=column(2, np.int64) + shift,
        right=column(3, np.int64) + shift,
        action=column(4, np.int64),
        roots=roots,
        max_depth=int(depths.max(initial=0)),
        depths=depths,
    )


@lru_cache(maxsize=4096)
def _compiled(tree: Tree) -> TreeTable:
    return compile_trees([tree])


def act(tree: Tree, obs: np.ndarray) -> np.ndarray:
    """Return the `(n,)` int actions `tree` takes on `obs` of shape `(n, obs_dim)`.

    Raises `ValueError` on a negative feature or action, a feature beyond `obs`'s columns, or NaN in `obs`.
    The fast path of `act_plain` (one compiled table for all rows), which it must equal.
    """
    obs = np.asarray(obs, dtype=float)
    if obs.ndim != 2:
        raise ValueError(f"obs must have shape (n, obs_dim), got shape {obs.shape}")
    return _compiled(tree).act(np.zeros(len(obs), dtype=np.int64), obs)


def act_plain(tree: Tree, obs: np.ndarray) -> np.ndarray:
    """Return the `(n,)` actions of `tree` on `obs` `(n, obs_dim)`, one row at a time from the root.

    The plain descent every fast path must equal (`act`, `TreeTable.act`, `TreeTable.bind`);
    tests compare them row for row. NaN goes right, as in the bound fast path.
    """
    obs = np.asarray(obs, dtype=float)
    if obs.ndim != 2:
        raise ValueError(f"obs must have shape (n, obs_dim), got shape {obs.shape}")
    out = np.empty(len(obs), dtype=np.int64)
    for r, row in enumerate(obs):
        node = tree
        while isinstance(node, Split):
            node = node.left if row[node.feature] <= node.threshold else node.right
        out[r] = node.action
    return out
