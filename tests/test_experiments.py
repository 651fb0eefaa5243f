"""The experiment grid, the metric, the report, and the quick command really run on a tiny grid."""

import itertools
import json

import numpy as np
import pytest

from pastel_lite import experiments as ex, metric, report
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.tree_formats import from_json


def test_true_preferences_are_the_35_grid_vectors():
    T = ex.true_preferences()
    assert T.shape == (35, 4) and np.allclose(T.sum(axis=1), 1) and (T >= 0).all()
    assert np.allclose(T * 4, np.round(T * 4)) and len(np.unique(T, axis=0)) == 35
    assert ex.true_preferences(d=2, step=0.5).tolist() == [[0, 1], [0.5, 0.5], [1, 0]]
    with pytest.raises(ValueError, match="step must divide 1"):
        ex.true_preferences(step=0.3)


def test_score_clips_and_reports_raw_values():
    scores, raw = metric.normalize(np.array([0.0, 0.5, 1.0, 1.2, -0.1]), dict(v_min=0.0, v_max=1.0))
    assert scores.tolist() == [0.0, 0.5, 1.0, 1.0, 0.0] and np.allclose(raw, [0, 0.5, 1, 1.2, -0.1])


@pytest.mark.parametrize("env_id", [CARTPOLE, POTHOLE])
def test_extreme_trees_are_valid_full_one_variable_trees(env_id):
    from pastel_lite.envs import env_info
    from pastel_lite.features import simplicity
    from pastel_lite.trees import Leaf, features_used, simplify, validate

    info, trees = env_info(env_id), ex.extreme_trees(env_id)
    assert trees[: info.n_actions] == [Leaf(a) for a in range(info.n_actions)]
    full = trees[info.n_actions :]
    assert len(full) == info.obs_dim * info.n_actions and len(set(full)) == len(full)
    for tree in full:
        assert validate(tree, env_id) is tree and simplify(tree) == tree  # no branch is redundant
        assert simplicity(tree, env_id) == 0.0 and len(features_used(tree)) == 1


def test_reference_cache_key_names_the_seeds_and_the_populations():
    settings = ex.ExperimentConfig().settings()
    assert settings["reference_seeds"] == ex.REFERENCE_SEEDS
    assert set(settings["populations"]) == {CARTPOLE, POTHOLE}
    assert ex.ExperimentConfig.quick().settings() != settings


def test_jobs_cover_the_papers_grid():
    config = ex.ExperimentConfig()
    t2 = ex.jobs_for("table2", [POTHOLE, CARTPOLE], config)
    assert {(j.env_id, j.regime) for j in t2} == {
        (POTHOLE, "beta10"),
        (POTHOLE, "eps0.05"),
        (POTHOLE, "eps0.25"),
        (CARTPOLE, "beta10"),
    }
    assert len(ex.jobs_for("table3", [CARTPOLE], config)) == 7 * 35 * 3
    everything = ex.jobs_for("all", [POTHOLE], config)
    assert len(everything) == len({j.key for j in everything}) == (9 + 3 * 2) * 105
    with pytest.raises(ValueError, match="unknown command 'table9'"):
        ex.jobs_for("table9", [POTHOLE], config)


def test_queries_to_reach():
    assert ex.queries_to_reach(np.array([0.5, 0.96, 0.9, 0.97, 0.98])) == 4  # reached and stays
    assert ex.queries_to_reach(np.array([0.96, 0.97])) == 1
    assert ex.queries_to_reach(np.array([0.5, 0.6])) is None and ex.queries_to_reach(None) is None


@pytest.mark.integration
def test_quick_command_runs_and_reruns_skip_finished_rows(tmp_path):
    argv = [
        "table3",
        "--quick",
        "--env",
        POTHOLE,
        "--n-thetas",
        "1",
        "--out",
        str(tmp_path / "res"),
        "--references",
        str(tmp_path / "ref"),
        "--no-progress",
    ]
    assert ex.main(argv) == 0
    rows = ex.read_rows(tmp_path / "res" / "runs.csv")
    assert sorted(r["method"] for r in rows) == sorted(
        ["PASTEL", "PASTEL-DTEA", "PASTEL-ITER", "PASTEL-PFF", "PASTEL-CSS", "PASTEL-EQ7", "PASTEL-EQ8"]
    )
    for r in rows:
        assert 0 <= float(r["score"]) <= 1 and int(r["clipped"]) == (not 0 <= float(r["raw_score"]) <= 1)
        assert len(json.loads(r["curve"])) == int(r["queries"]) == 40 and json.loads(r["tree"])
        u, lo, hi = np.array(json.loads(r["curve_utility"])), float(r["v_min"]), float(r["v_max"])
        assert u[-1] == float(r["utility"])  # the same dot product, so the same bits
        assert np.allclose(json.loads(r["curve"]), np.clip((u - lo) / (hi - lo), 0, 1), atol=6e-6)
    refs = json.loads((tmp_path / "ref" / f"{POTHOLE}.json").read_text())
    entry = refs["entries"]["0"]
    assert entry["v_min"] < entry["v_max"]
    assert "PASTEL-DTEA" in (tmp_path / "res" / "table3.md").read_text()
    chosen = next(r for r in rows if r["method"] == "PASTEL")
    tree = from_json(chosen["tree"])
    quick = ex.ExperimentConfig.quick()
    assert np.isclose(
        ex.normalized_score(POTHOLE, ex.true_preferences()[0], tree, quick, tmp_path / "ref"),
        float(chosen["score"]),
    )
    assert (tmp_path / "res" / "curves.png").exists() and (tmp_path / "res" / "figure2.png").exists()
    ex.main(argv)  # everything is cached: no new rows
    assert len(ex.read_rows(tmp_path / "res" / "runs.csv")) == 7


_SEEDS = itertools.count()


def _row(
    method: str,
    score: float,
    curve: list[float],
    regime: str = "beta10",
    clipped: int = 0,
    utility: float | None = None,
    theta_index: int = 0,
    seed: int | None = None,
) -> dict:
    seed = next(_SEEDS) if seed is None else seed  # a run of its own unless told otherwise
    return dict(
        env=POTHOLE,
        method=method,
        regime=regime,
        seed=str(seed),
        score=str(score),
        clipped=str(clipped),
        curve=json.dumps(curve),
        cosine="[]" if method == "RDPS" else json.dumps([0.5, 0.9]),
        theta_index=str(theta_index),
        v_min="0.0",
        v_max="1.0",
        utility=str(score if utility is None else utility),
    )


def test_report_summarises_rows_into_tables_beside_the_paper():
    rows = [
        _row("PASTEL", 0.9, [0.5, 0.9], seed=0),
        _row("PASTEL", 1.0, [0.7, 1.0], clipped=1, utility=1.2, seed=1),
        _row("RDPS", 0.8, [0.6, 0.8], seed=0),  # the pair of PASTEL's seed 0 only
    ]
    stats = report.summarize(rows)
    pastel = stats[(POTHOLE, "PASTEL", "beta10")]
    assert pastel["n"] == 2 and pastel["clipped"] == 1 and np.isclose(pastel["mean"], 0.95)
    assert np.isclose(pastel["se"], 0.05) and np.allclose(pastel["curve"], [0.6, 0.95])
    assert (
        np.isnan(stats[(POTHOLE, "RDPS", "beta10")]["se"])
        and stats[(POTHOLE, "RDPS", "beta10")]["cosine"] is None
    )
    tables = report.markdown_tables(rows)
    assert (
        '| β = 10 (paper: "easy") | 0.9500 ± 0.0500 | 0.8000 ± nan | – | 2 (1)/1 (0) | 0.9772 ± 0.0042 |'
        in tables["table2.md"]
    )
    assert f"| {POTHOLE} | PASTEL | 0.600 | 0.600 | 0.950 | 2 | 2 (0 of 1 never) |" in tables["curves.md"]
    assert f"| {POTHOLE} | RDPS | 0.600 | 0.600 | 0.800 | not within 2 | – |" in tables["curves.md"]
    assert list(report.REGIME_LABELS) == list(ex.REGIMES) and ex.markdown_tables is report.markdown_tables


def test_best_known_bounds_widen_to_the_best_run_per_true_preference():
    rows = [
        _row("PASTEL", 1.0, [1.0], clipped=1, utility=1.2),
        _row("RDPS", 0.6, [0.6]),
        _row("PASTEL", 0.5, [0.5], theta_index=1),
        _row("RDPS", 0.0, [0.0], clipped=1, utility=-0.5, theta_index=1),
    ]
    assert np.allclose(report.best_known_scores(rows), [1.0, 0.5, 1 / 1.5, 0.0])  # v_max 1.2; v_min -0.5
    table = report.markdown_tables(rows)["table3.md"]
    assert f"true preferences whose reference v_max a run beat: {POTHOLE} 1." in table
    assert "| PASTEL | 0.8333 ± 0.1667 |" in table and "| RDPS | 0.2500 ± 0.2500 |" in table


def test_queries_to_rdps_final_pairs_each_run_with_the_rdps_run_of_its_theta_and_seed():
    rows = [
        _row("RDPS", 0.8, [0.5, 0.8], theta_index=0, seed=0),
        _row("RDPS", 0.95, [0.9, 0.95], theta_index=0, seed=1),
        _row("RDPS", 0.5, [0.2, 0.5], theta_index=1, seed=0),
        _row("RDPS", 0.7, [0.7, 0.7], theta_index=2, seed=0),  # no PASTEL run to pair with
        _row("PASTEL", 0.9, [0.7, 0.85, 0.9], theta_index=0, seed=0),  # >= 0.8 from query 2
        _row("PASTEL", 0.94, [0.9, 0.96, 0.94], theta_index=0, seed=1),  # ends below 0.95: never
        _row("PASTEL", 0.7, [0.6, 0.4, 0.7], theta_index=1, seed=0),  # >= 0.5 from query 3
        _row("PASTEL", 0.1, [0.1, 0.1, 0.1], theta_index=3, seed=0),  # no RDPS run to pair with
    ]
    assert report.queries_to_match(rows, POTHOLE, "PASTEL") == (3.0, 1, 3)  # median of 2, 3, never
    assert report.queries_to_match(rows, POTHOLE, "PASTEL", regime="eps0.25") == (None, 0, 0)
    half = [r for r in rows if (r["method"], r["theta_index"]) != ("PASTEL", "1")]
    assert report.queries_to_match(half, POTHOLE, "PASTEL") == (None, 1, 2)  # half never: no median
    table = report.markdown_tables(rows)["curves.md"]
    assert f"| {POTHOLE} | PASTEL | 0.575 | 0.575 | 0.660 | not within 3 | 3 (1 of 3 never) |" in table
    line = f"| {POTHOLE} | PASTEL | 0.567 | 0.567 | 0.647 | not within 3 | not within 3 (1 of 2 never) |"
    assert line in report.markdown_tables(half)["curves.md"]
