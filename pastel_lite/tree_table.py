"""`TreeTable`: many trees flattened into one node table, acting on a batch of rows at once.

The fast path of every rollout. `tree_acting.compile_trees` builds a table from tree values; this
module knows only the arrays, so it imports no tree values. `TreeTable.act` and the policies
`TreeTable.bind` returns must equal the plain recursive descent, `tree_acting.act_plain`, row for row
(tests/test_trees.py and tests/test_generation_speed_equivalence.py check it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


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
            _feature0=feature0,
            _threshold=threshold,
            _child2=2 * children,
            _feature2=np.repeat(feature0, 2),
            _threshold2=np.repeat(threshold, 2),
            _action2=self.action.take(children),
            _n_features=int(self.feature.max(initial=-1)) + 1,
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
            raise ValueError(
                f"tree_index has {len(tree_index)} entries but obs has {len(obs)} rows; "
                "give one tree index per row"
            )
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
            raise ValueError(
                f"a tree splits on feature {self.n_features - 1} but obs has only {obs_dim} "
                f"columns; pass observations with at least {self.n_features}"
            )
        if tree_index.size and not 0 <= tree_index.min() <= tree_index.max() < len(self.roots):
            k = len(self.roots)
            raise ValueError(
                f"tree_index must lie in 0..{k - 1} (the table holds {k} trees), "
                f"got values in {tree_index.min()}..{tree_index.max()}"
            )
        root = self.roots.take(tree_index)
        if self.max_depth == 0:
            actions = self.action.take(root)
            return lambda obs: actions.copy()
        base = np.arange(len(root), dtype=np.int64) * obs_dim  # row r's offset in obs.ravel()
        at_root = base + self._feature0.take(root)  # where each row's root test reads obs
        root_threshold, root2 = self._threshold.take(root), 2 * root
        feature2, threshold2, child2, action2 = self._feature2, self._threshold2, self._child2, self._action2
        row_depth = self._depths.take(tree_index) if prefix else None
        if prefix and np.all(
            row_depth[:-1] >= row_depth[1:]
        ):  # deepest first: level L needs the first k rows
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
                by_column.extend(
                    [
                        rows + n * self._feature0.take(root),
                        n * feature2,
                        buffers[-1],
                        [(rows[:k], *(b[:k] for b in buffers)) for k, _ in levels],
                    ]
                )
            start, feature_at, edge, steps = by_column
            flat = obs.T.ravel().astype(float)  # float32 -> float64 is exact, so are the comparisons
            np.add(root2, flat.take(start) <= root_threshold, out=edge)  # 2 node + goes_left
            for (
                rows_k,
                node2,
                at,
                value,
                threshold,
                goes_left,
                edge_k,
            ) in steps:  # methods: no np.take wrapper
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
        raise ValueError(
            f"node {i} is neither a split (feature >= 0) nor a leaf (feature -1, action >= 0): "
            f"feature {feature[i]}, action {action[i]}"
        )
    index = np.concatenate((table.left, table.right, table.roots))
    if index.min() < 0 or index.max() >= n:
        for name, part in (("left", table.left), ("right", table.right), ("roots", table.roots)):
            if part.size and not 0 <= part.min() <= part.max() < n:
                raise ValueError(
                    f"{name} must index nodes 0..{n - 1}, got values in {part.min()}..{part.max()}"
                )


def _check_no_nan(obs: np.ndarray) -> None:
    """Raise `ValueError` naming the rows of `obs` that hold a NaN."""
    nan = np.isnan(obs)
    if nan.any():
        rows = np.flatnonzero(nan.reshape(len(obs), -1).any(axis=1))
        shown = ", ".join(map(str, rows[:10].tolist())) + (", ..." if len(rows) > 10 else "")
        raise ValueError(
            f"obs has NaN in {len(rows)} row(s) ({shown}); a tree cannot act on NaN "
            "(it would go right at every split): drop or fill those rows first"
        )
