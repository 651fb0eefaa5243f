"""scripts/rerun_methods.py: which rows a rerun keeps, the committed order, what changed, adopting."""

import importlib.util
from pathlib import Path

import pytest

from pastel_lite.runs_file import COLUMNS, read_rows, write_rows

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("rerun_methods", ROOT / "scripts" / "rerun_methods.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row(env, method, regime, theta, seed, **values):
    out = {c: "0" for c in COLUMNS}
    out.update(env=env, method=method, regime=regime, theta_index=str(theta), seed=str(seed))
    out.update({k: str(v) for k, v in values.items()})
    return out


COMMITTED = [
    row("CartPole-v1", "PASTEL", "beta10", 0, 0, score=0.9),
    row("CartPole-v1", "RDPS", "beta10", 0, 0, score=0.7),
    row("PotholeWorld-v0", "PASTEL", "drift", 3, 1, score=0.8),
    row("PotholeWorld-v0", "PASTEL", "beta10", 3, 1, score=0.95),
]


def test_kept_rows_leave_out_the_selection_only(script):
    assert script.kept_rows(COMMITTED, ["PASTEL"]) == [COMMITTED[1]]
    assert script.kept_rows(COMMITTED, ["PASTEL"], envs=["PotholeWorld-v0"]) == COMMITTED[:2]
    assert script.kept_rows(COMMITTED, ["PASTEL"], regimes=["drift"]) == [COMMITTED[i] for i in (0, 1, 3)]
    assert script.kept_rows(COMMITTED, ["PASTEL-PFF"]) == COMMITTED


def test_rows_go_back_in_committed_order_and_new_ones_last(script):
    new = row("CartPole-v1", "PASTEL-INFO", "beta10", 0, 0)
    shuffled = [COMMITTED[3], new, COMMITTED[0], COMMITTED[2], COMMITTED[1]]
    assert script.in_committed_order(COMMITTED, shuffled) == [*COMMITTED, new]
    with pytest.raises(ValueError, match="PotholeWorld-v0/PASTEL/drift/3/1 twice"):
        script.in_committed_order(COMMITTED, [COMMITTED[2], dict(COMMITTED[2])])


def test_changes_ignore_seconds_only(script):
    slower = dict(COMMITTED[0], seconds="9.5")
    other_tree = dict(COMMITTED[2], score="0.81")
    fresh = row("CartPole-v1", "PASTEL-INFO", "beta10", 0, 0)
    got = script.changes(COMMITTED, [slower, other_tree, COMMITTED[3], fresh])
    assert got == {
        ("CartPole-v1", "PASTEL", "beta10"): (0, 1),
        ("CartPole-v1", "PASTEL-INFO", "beta10"): (1, 1),
        ("PotholeWorld-v0", "PASTEL", "beta10"): (0, 1),
        ("PotholeWorld-v0", "PASTEL", "drift"): (1, 1),
    }


def test_adopt_refuses_an_unfinished_rerun(script, tmp_path, monkeypatch):
    results = tmp_path / "shipped"
    results.mkdir()
    write_rows(results / "runs.csv", COMMITTED)
    monkeypatch.setattr(script, "RESULTS", results)
    out = tmp_path / "rerun"
    out.mkdir()
    write_rows(out / "runs.csv", [COMMITTED[1], dict(COMMITTED[0], seconds="2")])
    with pytest.raises(SystemExit, match="lacks 2 committed rows"):
        script.adopt(out)
    assert read_rows(results / "runs.csv") == COMMITTED  # untouched
    write_rows(out / "runs.csv", [COMMITTED[3], COMMITTED[2], COMMITTED[1], dict(COMMITTED[0], seconds="2")])
    script.adopt(out)
    assert read_rows(results / "runs.csv") == [dict(COMMITTED[0], seconds="2"), *COMMITTED[1:]]


def test_the_selection_is_checked_against_the_grid_not_the_committed_rows(script):
    assert script.grid_runs(["PASTEL-LIB"], None, None) == 2 * 35 * 3  # a method new to runs.csv runs too
    assert script.grid_runs(["PASTEL-LIB"], ["PotholeWorld-v0"], ["beta10"]) == 35 * 3
    assert script.grid_runs(["PASTEL-LIB"], ["CartPole-v1"], None) == 0  # PASTEL's own default there
    assert script.grid_runs(["PASTEL-INFO"], None, ["drift"]) == 0  # the grid runs it at beta 10 and eps 0.25
    with pytest.raises(SystemExit, match="the grid runs no rows of methods"):
        script.rerun(["PASTEL-INFO"], Path("unused"), None, ["drift"], 1)
