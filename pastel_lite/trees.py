"""Decision-tree policies: immutable values, vectorised acting, structure queries, validation.

A tree is a `Leaf(action)` or a `Split(feature, threshold, left, right)`; an observation goes
left when `obs[feature] <= threshold`. A *path* names a node by the turns from the root:
a tuple of 0 (left) and 1 (right), `()` being the root. Conversions to and from JSON,
scikit-learn, text, Python and DOT live in `tree_formats`; the compiled node table in `tree_table`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Union

import numpy as np

from pastel_lite.envs import env_info
from pastel_lite.tree_table import TreeTable  # noqa: F401  (re-exported)

Path = tuple[int, ...]
_MAX_INDEX = 2**31
"""Feature and action indices lie in 0..2**31 - 1 (they are stored as int64 and name a column / an action)."""


def _literal(value: object) -> str:
    """Python source for a node field: ints and floats as plain literals (`float('inf')` for inf)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return repr(int(value))
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return repr(number) if math.isfinite(number) else f"float('{number}')"
    return repr(value)


_PICTURE: list[Callable[[object], str | None]] = []
"""The SVG maker of trees in notebooks, registered by `render` when it is imported (the package's
`__init__` imports it): trees do not import the renderer, which imports trees."""


def set_picture(make_svg: Callable[[object], str | None]) -> None:
    """Register `make_svg(tree) -> svg or None` as what `_repr_svg_` shows in notebooks."""
    _PICTURE[:] = [make_svg]


def _picture(tree: object) -> str | None:
    return _PICTURE[0](tree) if _PICTURE else None


@dataclass(frozen=True, slots=True)
class Leaf:
    """A leaf that always takes `action`."""

    action: int

    def __repr__(self) -> str:
        return f"Leaf({_literal(self.action)})"

    def _repr_svg_(self) -> str | None:
        return _picture(self)


_SPLIT_FIELDS = ("feature", "threshold", "left", "right")


@dataclass(frozen=True)
class Split:
    """An axis-aligned split: `obs[feature] <= threshold` goes `left`, otherwise `right`."""

    # Slots by hand (not `slots=True`) to add `_hash`: the dataclass hash of the fields, kept after
    # its first use. Trees are dict keys and set members everywhere (the evaluator's cache, the
    # EA's bookkeeping), and the generated hash walks the whole tree each time.
    __slots__ = (*_SPLIT_FIELDS, "_hash")

    feature: int
    threshold: float
    left: Tree
    right: Tree

    def __hash__(self) -> int:
        try:
            return self._hash
        except AttributeError:
            value = hash((self.feature, self.threshold, self.left, self.right))  # the dataclass hash
            object.__setattr__(self, "_hash", value)
            return value

    def __getstate__(self) -> list:
        return [self.feature, self.threshold, self.left, self.right]  # as `slots=True` pickles

    def __setstate__(self, state: list) -> None:
        for name, value in zip(_SPLIT_FIELDS, state):
            object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        """Python that rebuilds the tree exactly: `eval(repr(t)) == t` (shortest round-trip floats)."""
        return f"Split({_literal(self.feature)}, {_literal(self.threshold)}, {self.left!r}, {self.right!r})"

    def _repr_svg_(self) -> str | None:
        return _picture(self)


Tree = Union[Leaf, Split]  # noqa: UP007 (a runtime alias: `|` needs Python 3.10 classes)


# --- structure -------------------------------------------------------------------------------


def depth(tree: Tree) -> int:
    """Return the number of splits on the longest root-to-leaf path (a leaf has depth 0)."""
    if isinstance(tree, Leaf):
        return 0
    return 1 + max(depth(tree.left), depth(tree.right))


def n_leaves(tree: Tree) -> int:
    """Return the number of leaves."""
    if isinstance(tree, Leaf):
        return 1
    return n_leaves(tree.left) + n_leaves(tree.right)


def n_splits(tree: Tree) -> int:
    """Return the number of internal (split) nodes."""
    return n_leaves(tree) - 1


def features_used(tree: Tree) -> frozenset[int]:
    """Return the set of observation indices the tree splits on."""
    if isinstance(tree, Leaf):
        return frozenset()
    return frozenset({tree.feature}) | features_used(tree.left) | features_used(tree.right)


def split_features(tree: Tree) -> list[int]:
    """Return the feature index of every split, in preorder (with repeats)."""
    if isinstance(tree, Leaf):
        return []
    return [tree.feature, *split_features(tree.left), *split_features(tree.right)]


def leaf_actions(tree: Tree) -> list[int]:
    """Return the action of every leaf, left to right."""
    if isinstance(tree, Leaf):
        return [tree.action]
    return leaf_actions(tree.left) + leaf_actions(tree.right)


def nodes(tree: Tree, path: Path = ()) -> Iterator[tuple[Path, Tree]]:
    """Yield `(path, subtree)` for every node, in preorder."""
    stack = [(path, tree)]  # a stack, not nested generators: each node is yielded once, not once per level
    while stack:
        path, node = stack.pop()
        yield path, node
        if isinstance(node, Split):
            stack.append((path + (1,), node.right))
            stack.append((path + (0,), node.left))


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


# --- acting: compile tree values into a `TreeTable` (tree_table) -------------------------


def _where(tree: Tree, i: int) -> str:
    """Name node `i` (in preorder, as `_flat` numbers them) of `tree` for an error message."""
    path = next(p for k, (p, _) in enumerate(nodes(tree)) if k == i)
    return f"node at path {path}" if path else "the root"


def _node_index(value: object, what: str, tree: Tree, i: int) -> int:
    """Return `value` as a non-negative int, or raise `ValueError` naming node `i` of `tree`."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= value < _MAX_INDEX:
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
            action.append(a if type(a) is int and 0 <= a < _MAX_INDEX else _node_index(a, "action", tree, i))
            return i
        if not isinstance(node, Split):
            raise ValueError(f"{_where(tree, i)}: expected Leaf or Split, got {type(node).__name__}")
        action.append(-1)
        f, t = node.feature, node.threshold  # plain values pass two type tests; the rest is checked
        feature[i] = f if type(f) is int and 0 <= f < _MAX_INDEX else _node_index(f, "feature", tree, i)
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


# --- validation ------------------------------------------------------------------------------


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
