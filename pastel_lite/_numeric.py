"""Small numeric helpers shared by the preference maths: a checked float array, a stable sigmoid."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def as_finite(x: ArrayLike, name: str, shape: str, ndim: int | None = None) -> np.ndarray:
    """Return `x` as a float array, raising `ValueError` if it is NaN/inf or has the wrong ndim.

    `shape` is the expected shape in words (e.g. "(n, d)"), quoted in the message.
    """
    arr = np.asarray(x, dtype=float)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have shape {shape}, got an array of shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name} must be finite, but {bad} entries are NaN or inf")
    return arr


def sigmoid(x: ArrayLike) -> np.ndarray:
    """Logistic function `1 / (1 + exp(-x))`, warning-free for any finite `x` (and for ±inf).

    >>> sigmoid([-1e6, 0.0, 1e6]).tolist()
    [0.0, 0.5, 1.0]
    """
    x = np.asarray(x, dtype=float)
    # exp(-log(1 + exp(-x))) never overflows: logaddexp is stable and exp only underflows.
    return np.exp(-np.logaddexp(0.0, -x))
