"""Conversions of tree policies: one import for JSON, scikit-learn, text rules, Python source, DOT.

Each part lives in a module of its own, and every name is importable from here:

- `tree_json`: versioned JSON documents (`to_json`, `from_json`, `trees_to_json`,
  `trees_from_json`, `to_dict`, `from_dict`, `loads`), read through `strict_json`;
- `tree_sklearn`: `from_sklearn`;
- `tree_exports`: `to_text`, `to_python`, `to_dot` and `ACTION_COLORS`.
"""

from __future__ import annotations

from pastel_lite.tree_exports import ACTION_COLORS, to_dot, to_python, to_text
from pastel_lite.tree_json import (
    SCHEMA,
    TREES_SCHEMA,
    VERSION,
    TreeBundle,
    from_dict,
    from_json,
    loads,
    to_dict,
    to_json,
    trees_from_json,
    trees_to_json,
)
from pastel_lite.tree_sklearn import from_sklearn

__all__ = [
    "ACTION_COLORS", "SCHEMA", "TREES_SCHEMA", "VERSION", "TreeBundle", "from_dict", "from_json",
    "from_sklearn", "loads", "to_dict", "to_dot", "to_json", "to_python", "to_text", "trees_from_json",
    "trees_to_json",
]  # fmt: skip
