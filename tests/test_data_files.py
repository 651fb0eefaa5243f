"""The shipped data are package data, writes go elsewhere, and the hosted notebooks' first cell."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path, PurePosixPath

import numpy as np
import pytest

import pastel_lite
from pastel_lite import experiments as ex
from pastel_lite.data_files import shipped, user_cache_dir
from pastel_lite.envs import ENV_IDS, POTHOLE
from pastel_lite.json_cache import REFERENCES
from pastel_lite.person_scores import offer_hidden
from pastel_lite.rescoring import rescored
from pastel_lite.strongest_bounds import load_strongest, strongest_path

ROOT = Path(__file__).resolve().parents[1]


def _globbed(path: str, pattern: str) -> bool:
    """Whether setuptools' package-data `pattern` takes `path` (glob: `*` stays within one folder)."""
    path_, pattern_ = PurePosixPath(path), PurePosixPath(pattern)
    return len(path_.parts) == len(pattern_.parts) and path_.match(pattern)


def test_shipped_data_live_inside_the_package():
    package = Path(pastel_lite.__file__).resolve().parent
    assert shipped().resolve() == package / "data"
    for parts in [
        ("populations", "CartPole-v1.npz"),
        ("references", "viper.json"),
        ("results", "runs.csv"),
        ("sessions", "example-PotholeWorld-v0.jsonl"),
        ("classes", "example", "manifest.json"),
    ]:
        assert shipped(*parts).is_file(), parts
    assert ex.RESULTS == shipped("results") and ex.REFERENCES == shipped("references")


def test_package_data_globs_take_every_tracked_data_file_and_nothing_written_at_run_time():
    block = (
        (ROOT / "pyproject.toml").read_text().split("[tool.setuptools.package-data]\n")[1].split("\n\n")[0]
    )
    globs = [
        f"{package.strip(chr(34)).replace('.', '/').removeprefix('pastel_lite/')}/{pattern}"  # no tomllib
        for package, patterns in re.findall(r"^(\S+) = \[(.*)\]$", block, re.M)  # on 3.10
        for pattern in re.findall(r'"([^"]+)"', patterns)
    ]
    assert "data/results/*.csv" in globs and "data/classes/example/*.jsonl" in globs
    git = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "pastel_lite/data"], capture_output=True, text=True
    )
    listed = (
        git.stdout.split()
        if git.returncode == 0 and git.stdout
        else [  # else an unpacked sdist
            p.relative_to(ROOT).as_posix() for p in shipped().rglob("*") if p.is_file()
        ]
    )
    assert len(listed) > 40
    shipped_files = [p.removeprefix("pastel_lite/") for p in listed]
    assert [f for f in shipped_files if not any(_globbed(f, g) for g in globs)] == []
    for written in [
        "data/results/.runs.lock",
        "data/results/runs.csv.damaged",
        "data/results/reproduce.log",
        "data/references/quick/viper.json",
        "data/sessions/PotholeWorld-v0-20261216-101500.jsonl",
        "data/results/.runs.csv.tmp",
    ]:
        assert not any(_globbed(written, g) for g in globs), written


def test_user_cache_dir_follows_xdg_cache_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    if sys.platform.startswith("linux"):
        assert user_cache_dir() == tmp_path / "pastel-lite"
    assert user_cache_dir().name in ("pastel-lite", "Cache")


@pytest.mark.integration
def test_the_cli_writes_outside_the_package_by_default(monkeypatch, tmp_path, capsys):
    """Without --out and --references: ./pastel-results/quick and the user cache; never the package."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    before = sorted(p.relative_to(shipped()) for p in shipped().rglob("*"))
    assert ex.main(["figure2", "--quick", "--env", POTHOLE, "--n-thetas", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    results, references = tmp_path / "pastel-results" / "quick", user_cache_dir() / "references" / "quick"
    assert f"results: {results}; reference cache: {references}" in out
    assert len(ex.read_rows(results / "runs.csv")) == 2 and (references / f"{POTHOLE}.json").is_file()
    assert sorted(p.relative_to(shipped()) for p in shipped().rglob("*")) == before


def test_a_fresh_reference_cache_reuses_the_shipped_entries(tmp_path):
    """A new cache folder computes nothing the shipped references hold for the same settings."""
    config = ex.ExperimentConfig()
    shipped_entries = ex._load_json(ex.REFERENCES / f"{POTHOLE}.json", config.settings())
    assert len(shipped_entries) == 35, "the shipped references match the default config's settings"

    def refuse(calls):
        for call in calls:
            raise AssertionError(f"a shipped cache entry was recomputed: {call}")
        return []

    viper = ex.ensure_viper([POTHOLE], config, tmp_path, refuse)
    bounds = ex.ensure_references(POTHOLE, range(35), config, tmp_path, viper, refuse, progress=False)
    assert bounds == shipped_entries and not (tmp_path / f"{POTHOLE}.json").exists()
    assert ex._load_cache(tmp_path / f"{POTHOLE}.json", ex.ExperimentConfig.quick().settings()) == {}


def test_the_committed_results_are_complete_so_a_rerun_computes_nothing(tmp_path):
    """`make reproduce` on the committed data: every run and reference is found (checked on a copy)."""
    config = ex.ExperimentConfig()
    wanted = ex.jobs_for("all", ["CartPole-v1", POTHOLE], config)
    done = {tuple(r[c] for c in ex.KEY_COLUMNS) for r in ex.read_rows(ex.RESULTS / "runs.csv")}
    assert [j.key for j in wanted if j.key not in done] == []
    for env_id in ("CartPole-v1", POTHOLE):
        entries = ex._load_cache(ex.REFERENCES / f"{env_id}.json", config.settings())
        assert sorted(map(int, entries)) == config.thetas()
    viper = ex._load_cache(ex.REFERENCES / "viper.json", config.viper.settings())
    assert sorted(viper) == sorted(f"{e}/{s}" for e in ("CartPole-v1", POTHOLE) for s in config.seeds)


def test_every_committed_run_records_each_querys_utility_behind_its_curve():
    """Every run, of the paper's grid and of the people, can have its curve rescored: `curve` follows
    from `curve_utility` (a person scored by its own utility: between its own bounds)."""
    rows = ex.read_rows(ex.RESULTS / "runs.csv")
    config = ex.ExperimentConfig()
    grid = ex.jobs_for("all", ["CartPole-v1", POTHOLE], config) + ex.jobs_for(
        "people", ["CartPole-v1", POTHOLE], config
    )
    assert {j.key for j in grid} == {tuple(r[c] for c in ex.KEY_COLUMNS) for r in rows}
    for r in rows:
        u, lo, hi = np.array(json.loads(r["curve_utility"])), float(r["v_min"]), float(r["v_max"])
        assert len(u) == len(json.loads(r["curve"])) and u[-1] == float(r["utility"]), r
        assert np.allclose(json.loads(r["curve"]), np.clip((u - lo) / (hi - lo), 0, 1), atol=6e-6), r


def _first_code_cell(name: str) -> str:
    cells = json.loads((ROOT / "notebooks" / name).read_text())["cells"]
    return "".join(next(c for c in cells if c["cell_type"] == "code")["source"])


@pytest.mark.parametrize("name", ["00_start_here.ipynb", "09_label_trees_yourself.ipynb"])
def test_hosted_notebooks_install_the_package_only_when_it_is_missing(name, monkeypatch):
    from IPython.core.inputtransformer2 import TransformerManager

    code = compile(TransformerManager().transform_cell(_first_code_cell(name)), name, "exec")
    magics: list[tuple[str, str]] = []

    def run(importable: bool) -> dict:
        scope: dict = {}

        class Shell:  # what IPython does with `%pip ...`: expand {names} from the cell's scope, run pip
            def run_line_magic(self, magic: str, line: str) -> None:
                magics.append((magic, line.format(**scope)))

        scope["get_ipython"] = Shell
        if not importable:
            monkeypatch.setitem(sys.modules, "pastel_lite", None)  # `import pastel_lite` raises ImportError
        exec(code, scope)
        return scope

    run(importable=True)
    assert magics == [], "with pastel_lite importable (a checkout, nbmake) the first cell does nothing"
    scope = run(importable=False)
    assert magics == [("pip", f"install --quiet {scope['PASTEL_LITE_SOURCE']}")]
    assert scope["PASTEL_LITE_SOURCE"] == "pastel-lite"


def test_no_committed_run_is_clipped_under_the_shipped_bounds_the_peoples_included():
    """The strongest bounds (and the hidden taste's, `person_scores.offer_hidden`) are values no
    committed run beats: every row rescored with them lies in [0, 1] (the satisficer's share always does)."""
    rows = rescored(ex.read_rows(ex.RESULTS / "runs.csv"), load_strongest())
    hidden = [r for r in rows if r["regime"] == "hidden"]
    assert hidden and all("score_sweep" in r for r in hidden)  # rescored with the hidden taste's bounds
    assert [r for r in rows if r["clipped"] != "0" or not 0 <= float(r["raw_score"]) <= 1] == []


def test_the_shipped_hidden_taste_bounds_are_those_of_the_committed_runs(tmp_path):
    """`offer_hidden` bounds each theta's hidden taste by the shipped known trees, the committed runs'
    trees and the trees the file's hidden bounds hold: offering the committed runs to the shipped
    file changes nothing (rerun it after a rerun of the grid)."""
    for env_id in ENV_IDS:
        shipped_file = strongest_path(REFERENCES, env_id)
        shutil.copy(shipped_file, tmp_path)
        entries, _ = offer_hidden(env_id, tmp_path, ex.RESULTS)
        assert entries == load_strongest()[env_id]
        assert strongest_path(tmp_path, env_id).read_bytes() == shipped_file.read_bytes()
