"""Rescoring results rows with other bounds: exact from the utility, the sweep's score kept beside."""

import json

import pytest

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.rescoring import rescored
from pastel_lite.tables import markdown_tables, summarize


def _row(env, theta_index, utility, v_min=0.0, v_max=1.0, method="PASTEL"):
    raw = (utility - v_min) / (v_max - v_min)
    return dict(
        env=env, method=method, regime="beta10", theta_index=str(theta_index), seed="0", theta="1,0,0,0",
        score=str(min(max(raw, 0.0), 1.0)), raw_score=str(raw), clipped=str(int(raw > 1 or raw < 0)),
        utility=str(utility), v_min=str(v_min), v_max=str(v_max), curve="[0.5]", cosine="[]", queries="1",
    )  # fmt: skip


def test_rescored_rows_use_the_new_bounds_and_keep_the_sweeps():
    rows = [_row(CARTPOLE, 0, 1.2), _row(CARTPOLE, 1, 0.5), _row(POTHOLE, 0, 0.7)]
    assert rows[0]["clipped"] == "1"  # the sweep's v_max was beaten
    bounds = {CARTPOLE: {"0": dict(v_min=0.2, v_max=1.4)}}
    new = rescored(rows, bounds)
    assert float(new[0]["score"]) == pytest.approx(1.0 / 1.2)
    assert (new[0]["clipped"], new[0]["score_sweep"], new[0]["v_max_sweep"]) == ("0", "1.0", "1.0")
    assert float(new[0]["v_min"]) == 0.2 and float(new[0]["v_max"]) == 1.4
    assert new[1] == rows[1] and new[2] == rows[2]  # no bounds for those thetas: as written
    stats = summarize(new)[(CARTPOLE, "PASTEL", "beta10")]
    assert stats["mean"] == pytest.approx((1.0 / 1.2 + 0.5) / 2)
    assert stats["mean_sweep"] == pytest.approx((1.0 + 0.5) / 2) and stats["clipped"] == 0


def test_tables_of_rescored_rows_show_the_sweeps_scores_beside():
    rows = [_row(POTHOLE, 0, u, method=m) for m, u in (("PASTEL", 0.9), ("RDPS", 0.6), ("VIPER", 0.3))]
    rows += [dict(r, seed="1") for r in rows]
    new = rescored(rows, {POTHOLE: {"0": dict(v_min=0.0, v_max=1.8)}})
    tables = markdown_tables(new)
    assert "sweep bounds: PASTEL / RDPS / VIPER" in tables["table2.md"]
    assert "| 0.9000 / 0.6000 / 0.3000 |" in tables["table2.md"]
    assert "| 0.5000 ± 0.0000 | 0.3333 ± 0.0000 |" in tables["table2.md"]
    assert "scored with the sweep's reference bounds" in tables["table3.md"]
    assert "sweep bounds" not in markdown_tables(rows)["table2.md"]  # as written: no second column


def test_curves_are_rescored_from_their_utilities_and_rows_without_them_keep_theirs():
    written = dict(_row(CARTPOLE, 0, 1.2), curve="[0.5, 1.0]", curve_utility="[0.5, 1.2]")
    legacy = dict(_row(CARTPOLE, 0, 1.2), seed="1", curve="[0.5, 1.0]", curve_utility="")
    new, old = rescored([written, legacy], {CARTPOLE: {"0": dict(v_min=0.2, v_max=1.4)}})
    assert json.loads(new["curve"]) == [0.25, round(1.0 / 1.2, 5)]  # the sweep had clipped it to 1
    assert new["curve_sweep"] == "[0.5, 1.0]"
    assert json.loads(new["curve"])[-1] == round(float(new["score"]), 5)
    assert old["curve"] == "[0.5, 1.0]" and "curve_sweep" not in old  # nothing to rescore it with
