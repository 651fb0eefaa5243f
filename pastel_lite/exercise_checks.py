"""What a checked exercise is made of: `Exercise`, the `EXERCISES` registry and the answer tests.

A lesson's checkers (`exercises_00_04`, `exercises_05_08`) register here with `register`; the
helpers turn an answer into a number, array or function and say what is wrong with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from pastel_lite.data_files import shipped

RESULTS = shipped("results", "runs.csv")
"""The shipped runs.csv the exercises of notebooks 08 and 11 read."""


@dataclass(frozen=True)
class Exercise:
    """One checked exercise: what the answer is, a checker and a hint shown with a wrong answer."""

    key: str
    expects: str
    """What kind of answer the checker wants, e.g. "a float" or "a function f(p, w) -> (pairs,)"."""
    checker: Callable[[Any], str | None]
    """Returns None for a right answer, else what is wrong (may raise on a wrong type: `check` catches)."""
    hint: str


EXERCISES: dict[str, Exercise] = {}
"""Key `"NN.k"` -> its exercise."""


def register(key: str, expects: str, hint: str) -> Callable[[Callable[[Any], str | None]], Callable]:
    """Decorator: register the checker it wraps as exercise `key` in `EXERCISES`."""

    def add(checker: Callable[[Any], str | None]) -> Callable[[Any], str | None]:
        EXERCISES[key] = Exercise(key, expects, checker, hint)
        return checker

    return add


# --- shared helpers ------------------------------------------------------------------------------


def as_number(answer: Any, what: str) -> float:
    """`answer` as a finite float, or a TypeError/ValueError saying it is not one number."""
    if isinstance(answer, (bool, np.bool_)) or isinstance(answer, str):
        raise TypeError(f"{what} must be a number, got {answer!r}")
    value = np.asarray(answer, dtype=float)
    if value.size != 1:
        raise ValueError(f"{what} must be one number, got shape {value.shape}")
    value = float(value.reshape(()))
    if not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value}")
    return value


def close_to(answer: Any, reference: float, what: str, rtol: float = 1e-3, atol: float = 1e-6) -> str | None:
    """None if `answer` is one number close to `reference`, else what is wrong."""
    value = as_number(answer, what)
    if math.isclose(value, reference, rel_tol=rtol, abs_tol=atol):
        return None
    return f"{what} is {value:.6g}, which is not it."


def equal_integer(answer: Any, reference: int, what: str) -> str | None:
    """None if `answer` is the whole number `reference`, else what is wrong."""
    value = as_number(answer, what)
    if value != round(value):
        return f"{what} must be a whole number, got {value}"
    return None if int(value) == reference else f"{what} is {int(value)}, which is not it."


def arrays_close(
    got: Any, reference: np.ndarray, what: str, rtol: float = 1e-6, atol: float = 1e-9
) -> str | None:
    """None if `got` has `reference`'s shape and values, else the shape or the entry that differs most."""
    got = np.asarray(got, dtype=float)
    if got.shape != reference.shape:
        return f"{what} has shape {got.shape}, expected {reference.shape}"
    if np.allclose(got, reference, rtol=rtol, atol=atol):
        return None
    worst = int(np.argmax(np.abs(got - reference).ravel()))
    return f"{what} differs from the reference, most at entry {worst}: {got.ravel()[worst]:.6g}"


def as_function(answer: Any, what: str) -> Callable:
    """`answer` if it is callable, else a TypeError saying it must be a function."""
    if not callable(answer):
        raise TypeError(f"{what} must be a function, got {type(answer).__name__}")
    return answer


@lru_cache(maxsize=1)
def beta10_scores() -> dict[tuple[str, str], dict[int, list[float]]]:
    """(env, method) -> {theta_index: scores over seeds} for the beta = 10 rows of the shipped runs.csv."""
    from pastel_lite.experiments import read_rows

    groups: dict[tuple[str, str], dict[int, list[float]]] = {}
    for row in read_rows(RESULTS):
        if row["regime"] == "beta10":
            cell = groups.setdefault((row["env"], row["method"]), {})
            cell.setdefault(int(row["theta_index"]), []).append(float(row["score"]))
    return groups
