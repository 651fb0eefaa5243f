"""The modules split by concept keep every name importable from where it was: the same objects."""

from __future__ import annotations

import importlib

import pytest

MOVED = [  # (old module, new module, names the old module re-exports)
    (
        "session_log",
        "log_format",
        [
            "SCHEMA",
            "SCHEMA_VERSION",
            "CHOICES",
            "UPTO",
            "MAX_SEED",
            "Answer",
            "answer_o",
            "check_seed",
            "library_version",
            "new_header",
        ],
    ),
    ("session_log", "log_checks", ["ADDED_FIELDS", "config_from_dict"]),
    ("session_log", "log_writes", ["append_record", "append_damaged", "rewrite_log", "write_atomic"]),
    ("session_log", "log_lock", ["LogLock"]),
    (
        "session",
        "session_log",
        [
            "Answer",
            "LogLock",
            "LogScan",
            "read_log",
            "scan_log",
            "rewrite_log",
            "config_from_dict",
            "damage_hint",
            "SCHEMA_VERSION",
        ],
    ),
    ("session", "speculation", ["Speculation"]),
    (
        "render",
        "behaviour_pictures",
        [
            "behaviour_png",
            "behaviour_figure",
            "behaviour_summary",
            "THETA_LIMIT",
            "X_LIMIT",
            "_episode",
            "_behaviour_png",
        ],
    ),
    (
        "widgets",
        "belief_view",
        [
            "Belief",
            "belief",
            "belief_html",
            "belief_svg",
            "weight_shares",
            "SURE_CONFIDENCE",
            "SURE_BITS",
            "TOL",
            "_BELIEFS",
        ],
    ),
    (
        "widgets",
        "tree_panels",
        ["feature_table", "natural_svg", "png_img", "tree_block", "TEXT_RULES_LEAVES", "TREE_BOX_HEIGHT"],
    ),
    ("exercises", "exercise_checks", ["EXERCISES", "Exercise"]),
    ("exercises", "exercise_checks", ["RESULTS"]),
]


@pytest.mark.parametrize("old, new, names", MOVED, ids=[f"{o}<-{n}" for o, n, _ in MOVED])
def test_the_old_module_re_exports_the_moved_names(old: str, new: str, names: list[str]) -> None:
    old_module = importlib.import_module(f"pastel_lite.{old}")
    new_module = importlib.import_module(f"pastel_lite.{new}")
    for name in names:
        assert getattr(old_module, name) is getattr(new_module, name), f"{old}.{name} is not {new}.{name}"


def test_importing_exercises_registers_every_notebook_s_checkers() -> None:
    from pastel_lite.exercises import EXERCISES

    notebooks = {key.split(".")[0] for key in EXERCISES}
    assert {"00", "02", "03", "04"} <= notebooks  # exercises_00_04
    assert {"05", "06", "07", "08"} <= notebooks  # exercises_05_08
