"""Tree policies as values: `Leaf` and `Split`, and the questions about their shape.

A tree is a `Leaf(action)` or a `Split(feature, threshold, left, right)`; an observation goes
left when `obs[feature] <= threshold`. Trees are immutable and hashable, compare by structure,
and their `repr` is Python that rebuilds them exactly. A *path* names a node by the turns from
the root: a tuple of 0 (left) and 1 (right), `()` being the root (`nodes` yields them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Union

import numpy as np

Path = tuple[int, ...]
MAX_INDEX = 2**31
"""One past the largest feature or action index: indices lie in 0..2**31 - 1 (a column, an action)."""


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
