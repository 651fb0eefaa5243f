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
    (
        "trees",
        "tree_values",
        [
            "Leaf",
            "Split",
            "Tree",
            "Path",
            "depth",
            "n_leaves",
            "n_splits",
            "features_used",
            "split_features",
            "leaf_actions",
            "nodes",
            "set_picture",
        ],
    ),
    ("trees", "tree_paths", ["subtree_at", "replace_at", "path_conditions", "reaches"]),
    ("trees", "tree_simplify", ["simplify"]),
    ("trees", "tree_acting", ["act", "act_plain", "compile_trees"]),
    ("trees", "tree_table", ["TreeTable"]),
    ("trees", "tree_validation", ["validate"]),
    (
        "tree_formats",
        "tree_json",
        [
            "SCHEMA",
            "TREES_SCHEMA",
            "VERSION",
            "TreeBundle",
            "to_dict",
            "from_dict",
            "to_json",
            "from_json",
            "trees_to_json",
            "trees_from_json",
            "loads",
        ],
    ),
    ("tree_formats", "tree_exports", ["ACTION_COLORS", "to_text", "to_python", "to_dot"]),
    ("tree_formats", "tree_sklearn", ["from_sklearn"]),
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


@pytest.mark.parametrize("facade", ["trees", "tree_formats"])
def test_a_facade_exports_exactly_what_it_imports(facade: str) -> None:
    module = importlib.import_module(f"pastel_lite.{facade}")
    public = {n for n, v in vars(module).items() if not n.startswith("_") and n != "annotations"}
    public -= {n for n, v in vars(module).items() if type(v) is type(importlib)}  # submodules
    assert set(module.__all__) == public
    moved = {n for old, _, names in MOVED if old == facade for n in names}
    assert moved == public, f"{facade} re-exports names test_split_modules_names does not list"
