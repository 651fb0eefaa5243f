"""experiments and report split by concept: old import paths, one-way layers, typed config, files written."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import os
from pathlib import Path

import pytest

from pastel_lite import experiments as ex, report
from pastel_lite.envs import POTHOLE
from pastel_lite.experiment_config import ExperimentConfig, ViperSettings
from pastel_lite.experiment_grid import ABLATIONS, METHODS, REGIME_LABELS, REGIMES

PACKAGE = Path(ex.__file__).parent
LOWER = [  # the parts of experiments and report: none may import either
    "_worker_cache",
    "atomic_files",
    "experiment_config",
    "experiment_grid",
    "figures",
    "json_cache",
    "metric",
    "parallel",
    "readme_block",
    "reference_caches",
    "runs",
    "runs_file",
    "sweep",
    "tables",
]


def _imports(module: str) -> set[str]:
    """Every `pastel_lite` module `module` imports, at the top, lazily or under TYPE_CHECKING."""
    tree = ast.parse((PACKAGE / f"{module}.py").read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "pastel_lite":
                found |= {f"pastel_lite.{a.name}" for a in node.names}
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return {m for m in found if m.startswith("pastel_lite.")}


@pytest.mark.parametrize("module", LOWER)
def test_the_parts_never_import_experiments_or_report(module):
    upward = _imports(module) & {"pastel_lite.experiments", "pastel_lite.report"}
    assert not upward, f"{module} imports {upward}: the parts sit below experiments and report"


def test_report_does_not_import_experiments():
    assert "pastel_lite.experiments" not in _imports("report")
    assert "pastel_lite.report" in _imports("experiments")  # the one way the two are joined


@pytest.mark.parametrize(
    "old, names",
    [
        (ex, ["true_preferences", "normalized_score", "score_features", "reference_bounds", "extreme_trees"]),
        (ex, ["ExperimentConfig", "ViperSettings", "METHODS", "REGIMES", "REGIME_LABELS", "ABLATIONS"]),
        (ex, ["Job", "jobs_for", "run_job", "run_all", "COLUMNS", "KEY_COLUMNS", "LOCK_NAME"]),
        (ex, ["read_rows", "repair_results", "append_row", "results_lock", "ResultsLocked"]),
        (ex, ["ensure_viper", "ensure_references", "delayed_call", "as_finished", "cluster"]),
        (ex, ["markdown_tables", "summarize", "queries_to_reach", "write_report", "write_atomic", "PAPER"]),
        (report, ["summarize", "markdown_tables", "best_known_scores", "queries_to_reach", "KEY_COLUMNS"]),
        (report, ["readme_results", "replace_results_block", "paired_difference", "theta_means", "TARGET"]),
        (report, ["README_START", "README_END", "PAPER", "ABLATIONS", "REGIME_LABELS", "write_atomic"]),
    ],
)
def test_every_name_is_still_importable_from_its_old_module(old, names):
    for name in names:
        home = getattr(old, name)
        module = getattr(home, "__module__", None)
        if module and module.startswith("pastel_lite.") and module != old.__name__:
            assert getattr(importlib.import_module(module), name) is home
        assert name in old.__all__


def test_the_private_cache_names_keep_their_old_paths():
    from pastel_lite import json_cache

    assert ex._load_json is json_cache.load_json and ex._load_cache is json_cache.load_cache
    assert ex._save_json is json_cache.save_json and ex.REFERENCES is json_cache.REFERENCES


def test_regime_labels_are_made_from_the_regimes():
    assert list(REGIME_LABELS) == list(REGIMES) == list(report.REGIME_LABELS)
    assert REGIME_LABELS == {
        "beta10": 'β = 10 (paper: "easy")',
        "eps0.05": "ε = 0.05",
        "eps0.25": 'ε = 0.25 (paper: "medium")',
    }


def test_table3_rows_are_the_methods_without_the_baselines_and_extensions():
    assert ABLATIONS == (
        "PASTEL",
        "PASTEL-DTEA",
        "PASTEL-ITER",
        "PASTEL-PFF",
        "PASTEL-CSS",
        "PASTEL-EQ7",
        "PASTEL-EQ8",
    )
    extensions = {"PASTEL-FORGET", "PASTEL-INFO", "PASTEL-LIB", "PASTEL-NOLIB"}
    assert set(METHODS) - set(ABLATIONS) == {"RDPS", "VIPER"} | extensions


def test_viper_settings_are_typed_and_key_the_shipped_cache_as_before():
    assert ViperSettings().settings() == {"iterations": 10, "episodes": 10}  # no max_depth: the env's cap
    quick = ExperimentConfig.quick().viper
    assert quick.settings() == {"iterations": 2, "episodes": 2, "max_depth": 3}
    assert dataclasses.asdict(quick) == quick.settings()
    shipped = json.loads((ex.REFERENCES / "viper.json").read_text())["settings"]
    assert shipped == ExperimentConfig().viper.settings()
    with pytest.raises(ValueError, match=r"viper must be a ViperSettings .* got \{'iterations': 10\}"):
        ExperimentConfig(viper={"iterations": 10})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ViperSettings.episodes must be an int >= 1, got 0"):
        ViperSettings(episodes=0)
    with pytest.raises(ValueError, match=r"max_depth must be None \(the env's cap\) or an int >= 1, got 0"):
        ViperSettings(max_depth=0)


def test_the_shipped_config_json_is_the_default_config_byte_for_byte():
    text = json.dumps(ExperimentConfig().as_dict(), indent=1, default=str) + "\n"
    assert text == (ex.RESULTS / "config.json").read_text()


def _rows() -> list[dict]:
    def row(method: str, score: float, seed: int) -> dict:
        return dict(
            env=POTHOLE,
            method=method,
            regime="beta10",
            theta_index="0",
            seed=str(seed),
            score=str(score),
            clipped="0",
            curve=json.dumps([score / 2, score]),
            cosine="[]" if method != "PASTEL" else "[0.5, 0.9]",
            v_min="0.0",
            v_max="1.0",
            utility=str(score),
        )

    return [row("PASTEL", 0.9, 0), row("PASTEL", 0.8, 1), row("RDPS", 0.7, 0), row("VIPER", 0.6, 0)]


@pytest.mark.parametrize("config", [None, ExperimentConfig.quick()])
def test_write_report_returns_every_file_it_writes(tmp_path, config):
    out = tmp_path / "res"
    written = report.write_report(_rows(), out, config)
    assert len(set(written)) == len(written)
    assert sorted(written) == sorted(out.iterdir())
    assert (out / "config.json" in written) == (config is not None)
    if config is not None:
        assert json.loads((out / "config.json").read_text())["viper"] == config.viper.settings()


def test_write_report_of_no_rows_writes_and_returns_the_tables_only(tmp_path):
    written = report.write_report([], tmp_path)
    assert sorted(p.name for p in written) == ["curves.md", "table2.md", "table3.md"]
    assert sorted(written) == sorted(tmp_path.iterdir())


def test_report_tables_command_rewrites_a_results_folder_from_its_runs_csv(tmp_path, capsys):
    out = tmp_path / "res"
    report.write_report(_rows(), tmp_path / "first")
    ex.repair_results(out / "runs.csv")
    fd = os.open(out / "runs.csv", os.O_WRONLY | os.O_APPEND)
    try:
        for r in _rows():
            ex.append_row(fd, {c: r.get(c, "0") for c in ex.COLUMNS})
    finally:
        os.close(fd)
    assert report.main(["tables", "--results", str(out)]) == 0
    assert "wrote table2.md, table3.md, curves.md, figure2.png, curves.png" in capsys.readouterr().out
    for name in ("table2.md", "table3.md", "curves.md"):
        assert (out / name).read_text() == (tmp_path / "first" / name).read_text()
    with pytest.raises(SystemExit) as stop:
        report.main(["tables", "--results", str(tmp_path / "nothing")])
    assert stop.value.code == 2 and "tables needs --results FOLDER" in capsys.readouterr().err
