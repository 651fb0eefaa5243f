"""Decision-tree policies: one import for tree values, paths, acting, simplifying and validation.

A tree is a `Leaf(action)` or a `Split(feature, threshold, left, right)`; an observation goes
left when `obs[feature] <= threshold`. Each part lives in a module of its own, and every name is
importable from here:

- `tree_values`: `Leaf`, `Split`, `Tree`, `Path` and shape queries (`depth`, `n_leaves`, `nodes`, ...);
- `tree_paths`: `subtree_at`, `replace_at`, `path_conditions`, `reaches`;
- `tree_simplify`: `simplify`;
- `tree_acting`: `act`, `act_plain`, `compile_trees` (into a `TreeTable`, from `tree_table`);
- `tree_validation`: `validate`.

Conversions to and from JSON, scikit-learn, text, Python and DOT live in `tree_formats`.
"""

from __future__ import annotations

from pastel_lite.tree_acting import act, act_plain, compile_trees
from pastel_lite.tree_paths import path_conditions, reaches, replace_at, subtree_at
from pastel_lite.tree_simplify import simplify
from pastel_lite.tree_table import TreeTable
from pastel_lite.tree_validation import validate
from pastel_lite.tree_values import (
    Leaf,
    Path,
    Split,
    Tree,
    depth,
    features_used,
    leaf_actions,
    n_leaves,
    n_splits,
    nodes,
    set_picture,
    split_features,
)

__all__ = [
    "Leaf", "Path", "Split", "Tree", "TreeTable", "act", "act_plain", "compile_trees", "depth",
    "features_used", "leaf_actions", "n_leaves", "n_splits", "nodes", "path_conditions", "reaches",
    "replace_at", "set_picture", "simplify", "split_features", "subtree_at", "validate",
]  # fmt: skip
