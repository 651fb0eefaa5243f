"""Checked exercises for the notebooks: `check("02.1", answer)` says right, or what is wrong and a hint.

Every exercise with an answer is registered in `EXERCISES` under its key `"NN.k"` (notebook NN,
exercise k). Its checker computes the reference answer from the library, never from a typed
constant, and returns `None` when the answer is right or a sentence saying what is wrong.
`check` never raises on a wrong answer: a wrong value, type or shape, or an unknown key, gives a
message (and `False`). Open-ended exercises have no key; the notebooks say "open-ended: no check".

The machinery (`Exercise`, `EXERCISES`, the answer tests) is in `exercise_checks`; the checkers
are in `exercises_00_04` and `exercises_05_08`, one section per notebook. Importing this module
registers them all.
"""

from __future__ import annotations

from typing import Any

from pastel_lite import exercises_00_04, exercises_01_11, exercises_05_08  # noqa: F401  (registers checks)
from pastel_lite.exercise_checks import (  # noqa: F401  (re-exported)
    EXERCISES,
    RESULTS,  # noqa: F401  (re-exported: tests read the same rows)
    Exercise,
    register,
)


def check(key: str, answer: Any) -> bool:
    """Print whether `answer` solves exercise `key` (or what is wrong, with a hint); return True if right."""
    exercise = EXERCISES.get(key)
    if exercise is None:
        print(f"{key!r} is not a checked exercise; known keys: {', '.join(sorted(EXERCISES))}")
        return False
    try:
        problem = exercise.checker(answer)
    except Exception as error:  # a wrong type or shape: say so, never raise
        problem = f"could not check it ({type(error).__name__}: {error}); expected {exercise.expects}"
    if problem is None:
        print(f"{key}: right.")
        return True
    print(f"{key}: not yet. {problem}\n  hint: {exercise.hint}")
    return False
