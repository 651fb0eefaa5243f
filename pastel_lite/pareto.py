"""Pareto pruning: the candidates no other candidate beats on every feature (maximisation).

`y` dominates `x` when `y >= x` in every feature and `y > x` in at least one. A tree that is
dominated is worse than its dominator under every non-negative `theta`, so it is never the
answer and never worth a query.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite._numeric import as_finite

_BLOCK = 256  # candidates checked per vectorised step


def dominates(a: ArrayLike, b: ArrayLike) -> bool:
    """Return True if features `a` (d,) dominate `b` (d,): >= everywhere and > somewhere."""
    a = as_finite(a, "a", "(d,)", ndim=1)
    b = as_finite(b, "b", "(d,)", ndim=1)
    if a.shape != b.shape:
        raise ValueError(f"a and b must have the same shape (d,), got {a.shape} and {b.shape}")
    return bool(np.all(a >= b) and np.any(a > b))


def pareto_front(F: ArrayLike) -> np.ndarray:
    """Return the sorted row indices (k,) of the non-dominated rows of `F` (m, d).

    Equal rows are kept once, by their lowest index. Rows are visited in an order where a
    dominator always comes before the rows it dominates; each block of rows is checked against
    the front so far, then against itself. Cost O(m log m + m k d) for a front of k rows.

    >>> pareto_front([[1, 0], [0, 1], [0.5, 0.5], [0, 0], [1, 0]]).tolist()
    [0, 1, 2]
    """
    F = as_finite(F, "F", "(m, d)", ndim=2) + 0.0  # + 0.0 turns -0.0 into 0.0 for np.unique
    if F.shape[0] == 0:
        return np.zeros(0, dtype=int)
    rows, first = np.unique(F, axis=0, return_index=True)
    # Decreasing sum, then decreasing lexicographic: a dominator always comes first (floating
    # addition is monotone), and high-sum rows build a front that prunes the rest early.
    order = np.lexsort((*rows.T[::-1], rows.sum(axis=1)))[::-1]
    rows, first = rows[order], first[order]
    front = np.empty((0, F.shape[1]))
    keep = []
    for lo in range(0, len(rows), _BLOCK):
        block, index = rows[lo : lo + _BLOCK], first[lo : lo + _BLOCK]
        # Rows are distinct and earlier rows cannot be dominated by later ones, so ">= everywhere"
        # against an earlier row already means "dominated".
        alive = ~np.all(front[None, :, :] >= block[:, None, :], axis=2).any(axis=1)
        block, index = block[alive], index[alive]
        inside = np.all(block[None, :, :] >= block[:, None, :], axis=2)  # [x, y]: y >= x
        alive = ~np.tril(inside, k=-1).any(axis=1)
        front = np.concatenate([front, block[alive]])
        keep.append(index[alive])
    return np.sort(np.concatenate(keep))
