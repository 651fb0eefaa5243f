"""Decision-tree policies: immutable values, vectorised acting, structure queries, validation.

A tree is a `Leaf(action)` or a `Split(feature, threshold, left, right)`; an observation goes
left when `obs[feature] <= threshold`. A *path* names a node by the turns from the root:
a tuple of 0 (left) and 1 (right), `()` being the root. Conversions to and from JSON,
scikit-learn, text, Python and DOT live in `tree_formats` and are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Iterator, Sequence, Union

import numpy as np

from pastel_lite.envs import env_info

Path = tuple[int, ...]
_MAX_INDEX = 2**31
"""Feature and action indices lie in 0..2**31 - 1 (they are stored as int64 and name a column / an action)."""


@dataclass(frozen=True, slots=True)
class Leaf:
    """A leaf that always takes `action`."""

    action: int

    def __repr__(self) -> str:
        return f"Leaf({self.action})"

    def _repr_svg_(self) -> str | None:
        from pastel_lite.render import svg_or_none

        return svg_or_none(self)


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
    left: "Tree"
    right: "Tree"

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
        return f"Split({self.feature}, {self.threshold:.6g}, {self.left!r}, {self.right!r})"

    def _repr_svg_(self) -> str | None:
        from pastel_lite.render import svg_or_none

        return svg_or_none(self)


Tree = Union[Leaf, Split]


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


# --- acting ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TreeTable:
    """Many trees flattened into one node table, for acting with all of them at once.

    Node `i` is a split when `feature[i] >= 0`; a leaf points `left` and `right` at itself, so
    descending a fixed `max_depth` levels is safe for every row. The table is checked once, when
    it is built (every node a split or a leaf with an action >= 0, children in range); `act`
    and `bind` then only check what depends on their arguments (columns, NaN, tree indices).
    """

    feature: np.ndarray  # (n_nodes,) int, -1 at leaves
    threshold: np.ndarray  # (n_nodes,) float
    left: np.ndarray  # (n_nodes,) int
    right: np.ndarray  # (n_nodes,) int
    action: np.ndarray  # (n_nodes,) int, -1 at splits
    roots: np.ndarray  # (n_trees,) int, node index of each tree's root
    max_depth: int
    depths: np.ndarray | None = None  # (n_trees,) int, each tree's exact depth (None: max_depth for all)

    def __post_init__(self) -> None:
        _check_table(self)
        # Derived lookup arrays for `bind`, indexed by "edge" 2 i + goes_left of node i: leaves
        # test feature 0 against +inf (always "left"); `_child2` holds 2 * the right / left
        # child (a leaf: itself), `_action2` the action at that child.
        split = self.feature >= 0
        children = np.empty(2 * len(self.feature), dtype=np.int64)
        children[0::2], children[1::2] = self.right, self.left
        feature0 = np.where(split, self.feature, 0).astype(np.int64)
        threshold = np.where(split, self.threshold, np.inf).astype(float)
        derived = dict(
            _feature0=feature0, _threshold=threshold, _child2=2 * children,
            _feature2=np.repeat(feature0, 2), _threshold2=np.repeat(threshold, 2),
            _action2=self.action.take(children), _n_features=int(self.feature.max(initial=-1)) + 1,
        )
        if self.depths is None:
            derived["_depths"] = np.full(len(self.roots), self.max_depth, dtype=np.int64)
        else:
            derived["_depths"] = np.asarray(self.depths, dtype=np.int64)
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @property
    def n_features(self) -> int:
        """The number of obs columns the trees need: 1 + the largest split feature (0: leaves only)."""
        return self._n_features  # type: ignore[attr-defined]

    def act(self, tree_index: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Return `(n,)` actions: row `r` of `obs` `(n, obs_dim)` acted on by tree `tree_index[r]`.

        Seven array operations per level of the deepest tree (four at the root), whatever the
        number of rows. Raises `ValueError` on a NaN in `obs`, which no test `<=` can send left.
        """
        obs = np.asarray(obs)
        if obs.ndim not in (1, 2):
            raise ValueError(f"obs must have shape (n, obs_dim) or (n,), got shape {obs.shape}")
        if obs.dtype.kind in "fc":
            _check_no_nan(obs)
        obs_dim = obs.shape[1] if obs.ndim == 2 else 1
        if len(obs) != len(tree_index):
            raise ValueError(f"tree_index has {len(tree_index)} entries but obs has {len(obs)} rows; "
                             "give one tree index per row")
        return self._bind(tree_index, obs_dim, False)(obs)

    def bind(self, tree_index: np.ndarray, obs_dim: int) -> Callable[[np.ndarray], np.ndarray]:
        """Return `policy(obs (n, obs_dim)) -> (n,)` actions, row `r` by tree `tree_index[r]`.

        What depends only on the rows (roots, root tests, row offsets) is computed here once,
        so a rollout binds once per batch of rows and then pays only per level per step. When
        the rows come sorted by their tree's depth, deepest first, each level descends only
        the rows whose tree is deeper than it (the others already point at their leaf). The
        policy is the fast path of rollouts: it does not look for NaN (env observations are
        finite; a NaN goes right); `act` does.
        """
        return self._bind(tree_index, obs_dim, True)

    def _bind(self, tree_index: np.ndarray, obs_dim: int, prefix: bool) -> Callable[[np.ndarray], np.ndarray]:
        tree_index = np.asarray(tree_index, dtype=np.int64)
        if obs_dim < self.n_features:
            raise ValueError(f"a tree splits on feature {self.n_features - 1} but obs has only {obs_dim} "
                             f"columns; pass observations with at least {self.n_features}")
        if tree_index.size and not 0 <= tree_index.min() <= tree_index.max() < len(self.roots):
            k = len(self.roots)
            raise ValueError(f"tree_index must lie in 0..{k - 1} (the table holds {k} trees), "
                             f"got values in {tree_index.min()}..{tree_index.max()}")
        root = self.roots.take(tree_index)
        if self.max_depth == 0:
            actions = self.action.take(root)
            return lambda obs: actions.copy()
        base = np.arange(len(root), dtype=np.int64) * obs_dim  # row r's offset in obs.ravel()
        at_root = base + self._feature0.take(root)  # where each row's root test reads obs
        root_threshold, root2 = self._threshold.take(root), 2 * root
        feature2, threshold2, child2, action2 = self._feature2, self._threshold2, self._child2, self._action2
        row_depth = self._depths.take(tree_index) if prefix else None
        if prefix and np.all(row_depth[:-1] >= row_depth[1:]):  # deepest first: level L needs the first k rows
            deeper = [int(np.count_nonzero(row_depth > level)) for level in range(1, self.max_depth)]
        else:
            deeper = [len(root)] * (self.max_depth - 1)
        levels = [(k, base[:k]) for k in deeper if k]
        n = len(root)
        by_column: list = []  # offsets and buffers for an F-ordered obs (what gymnasium's CartPole returns)

        def column_policy(obs: np.ndarray) -> np.ndarray:
            # Row r, feature f sits at f * n + r of `obs.T.ravel()`, a view: no copy. Every level
            # writes into preallocated buffers (indices are valid by construction, so "clip"
            # never clips; it only spares `take` its buffered "raise" path).
            if not by_column:
                rows = np.arange(n, dtype=np.int64)
                buffers = [np.empty(n, dtype) for dtype in (np.int64, np.int64, float, float, bool, np.int64)]
                by_column.extend([rows + n * self._feature0.take(root), n * feature2, buffers[-1],
                                  [(rows[:k], *(b[:k] for b in buffers)) for k, _ in levels]])
            start, feature_at, edge, steps = by_column
            flat = obs.T.ravel().astype(float)  # float32 -> float64 is exact, so are the comparisons
            np.add(root2, flat.take(start) <= root_threshold, out=edge)  # 2 node + goes_left
            for rows_k, node2, at, value, threshold, goes_left, edge_k in steps:  # methods: no np.take wrapper
                child2.take(edge_k, out=node2, mode="clip")
                feature_at.take(node2, out=at, mode="clip")
                np.add(at, rows_k, out=at)
                flat.take(at, out=value, mode="clip")
                threshold2.take(node2, out=threshold, mode="clip")
                np.less_equal(value, threshold, out=goes_left)
                np.add(node2, goes_left, out=edge_k)
            return action2.take(edge)

        def policy(obs: np.ndarray) -> np.ndarray:
            obs = np.asarray(obs)
            if obs.flags.f_contiguous and not obs.flags.c_contiguous and obs.shape == (n, obs_dim):
                return column_policy(obs)
            flat = obs.ravel()
            edge = root2 + (flat.take(at_root) <= root_threshold)  # 2 node + goes_left
            for k, base_k in levels:
                node2 = child2.take(edge[:k])
                goes_left = flat.take(base_k + feature2.take(node2)) <= threshold2.take(node2)
                np.add(node2, goes_left, out=edge[:k])
            return action2.take(edge)

        return policy


def _check_table(table: TreeTable) -> None:
    """Raise `ValueError` unless every node of `table` is a split or a leaf and every index is in range."""
    n = len(table.feature)
    arrays = (table.threshold, table.left, table.right, table.action)
    if any(len(a) != n for a in arrays):
        raise ValueError(f"node arrays must have one entry per node, got lengths {[n, *map(len, arrays)]}")
    if not n:
        return
    feature, action = table.feature, table.action
    bad = (feature < -1) | ((feature < 0) & (action < 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"node {i} is neither a split (feature >= 0) nor a leaf (feature -1, action >= 0): "
                         f"feature {feature[i]}, action {action[i]}")
    index = np.concatenate((table.left, table.right, table.roots))
    if index.min() < 0 or index.max() >= n:
        for name, part in (("left", table.left), ("right", table.right), ("roots", table.roots)):
            if part.size and not 0 <= part.min() <= part.max() < n:
                raise ValueError(f"{name} must index nodes 0..{n - 1}, "
                                 f"got values in {part.min()}..{part.max()}")


def _check_no_nan(obs: np.ndarray) -> None:
    """Raise `ValueError` naming the rows of `obs` that hold a NaN."""
    nan = np.isnan(obs)
    if nan.any():
        rows = np.flatnonzero(nan.reshape(len(obs), -1).any(axis=1))
        shown = ", ".join(map(str, rows[:10].tolist())) + (", ..." if len(rows) > 10 else "")
        raise ValueError(f"obs has NaN in {len(rows)} row(s) ({shown}); a tree cannot act on NaN "
                         "(it would go right at every split): drop or fill those rows first")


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
    raise ValueError(f"{_where(tree, i)}: {what} must be a non-negative int below 2**31 ({hint}), "
                     f"got {shown}")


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
    arrays = (np.array(feature, dtype=np.int64), np.array(threshold, dtype=float), np.array(left, dtype=np.int64),
              np.array(right, dtype=np.int64), np.array(action, dtype=np.int64), np.array(depth(tree)))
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
    """
    obs = np.asarray(obs, dtype=float)
    if obs.ndim != 2:
        raise ValueError(f"obs must have shape (n, obs_dim), got shape {obs.shape}")
    return _compiled(tree).act(np.zeros(len(obs), dtype=np.int64), obs)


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


# --- conversions (tree_formats imports this module, so they are re-exported lazily) ----------

_FORMATS = (
    "to_dict", "from_dict", "to_json", "from_json", "trees_to_json", "trees_from_json",
    "from_sklearn", "to_text", "to_python", "to_dot",
)


def __getattr__(name: str) -> object:
    if name in _FORMATS:
        from pastel_lite import tree_formats

        return getattr(tree_formats, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
