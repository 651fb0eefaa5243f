"""The docs stand on their own and their numbers are generated: README's results block, API.md."""

import csv
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pastel_lite import report
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.rescoring import rescored
from pastel_lite.tables import curves_table

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "pastel_lite" / "data" / "results" / "runs.csv"


def _block(readme: str) -> str:
    start, end = readme.index(report.README_START), readme.index(report.README_END)
    return readme[start + len(report.README_START) + 1 : end]


def test_readme_results_block_is_generated_from_the_results_csv():
    assert _block((ROOT / "README.md").read_text()) == report.readme_results(
        RUNS, report.strongest_for(RUNS.parent)
    ), "README.md's results block differs from pastel_lite/data/results/runs.csv: run `make readme-results`"


def test_readme_results_quote_the_tables_the_experiments_wrote():
    block = report.readme_results(RUNS, report.strongest_for(RUNS.parent))
    table3 = (ROOT / "pastel_lite" / "data" / "results" / "table3.md").read_text()
    pastel_row = next(line for line in table3.splitlines() if line.startswith("| PASTEL |"))
    cartpole, pothole = pastel_row.split(" | ")[1], pastel_row.split(" | ")[3]
    assert f"| PASTEL | **{pothole}** |" in block and f"| **{cartpole}** |" in block


def _rows(scores: dict) -> list[dict]:
    """CSV rows for `{(env, method): [[score per seed] per theta]}`, 2 queries, no clipping."""
    rows = []
    for (env, method), per_theta in scores.items():
        for i, seeds in enumerate(per_theta):
            for seed, score in enumerate(seeds):
                rows.append(
                    dict(
                        env=env,
                        method=method,
                        regime="beta10",
                        theta_index=i,
                        seed=seed,
                        theta=["1,0,0,0", "0,0.5,0.5,0"][i],
                        score=score,
                        clipped=0,
                        utility=score,
                        v_min=0.0,
                        v_max=1.0,
                        queries=0 if method == "VIPER" else 2,
                        curve=json.dumps([score - 0.1, score]),
                        cosine="[]" if method != "PASTEL" else json.dumps([0.5, 0.75]),
                    )
                )
    return rows


def _write(path: Path, rows: list[dict]) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


SCORES = {
    (CARTPOLE, "PASTEL"): [[0.99, 0.97], [0.90, 0.80]],
    (CARTPOLE, "RDPS"): [[0.5, 0.6], [0.7, 0.4]],
    (CARTPOLE, "VIPER"): [[0.3, 0.3], [0.2, 0.2]],
    (POTHOLE, "PASTEL"): [[1.0, 0.98], [0.99, 0.97]],
    (POTHOLE, "RDPS"): [[0.6, 0.6], [0.6, 0.5]],
    (POTHOLE, "VIPER"): [[0.9, 0.9], [0.5, 0.5]],
}


def test_readme_results_computes_every_number_from_the_rows(tmp_path):
    block = report.readme_results(_write(tmp_path / "runs.csv", _rows(SCORES)))
    cart = np.array(SCORES[(CARTPOLE, "PASTEL")]).ravel()
    cell = f"{cart.mean():.4f} ± {cart.std(ddof=1) / 2:.4f}"  # 4 runs: s.e. = sd / sqrt(4)
    assert f"| **{cell}** |" in block
    assert "2 true preferences × 2 seeds" in block
    assert "PASTEL > VIPER > RDPS on PotholeWorld and PASTEL > RDPS > VIPER on CartPole" in block
    assert "meets the ≥ 0.98 target on PotholeWorld only" in block.replace("\n", " ")
    assert "the worst is θ = (0, 0.5, 0.5, 0) at 0.850" in block.replace("\n", " ")
    assert "CartPole PASTEL 0.750" in block.replace("\n", " ")  # the cosine after the last query
    assert "one fixed evaluation" in block.replace("\n", " ")  # no config.json beside this CSV


def test_readme_results_says_what_is_missing(tmp_path):
    rows = [r for r in _rows(SCORES) if r["method"] != "VIPER"]
    with pytest.raises(ValueError, match="lacks the beta = 10 runs of PotholeWorld-v0 VIPER"):
        report.readme_results(_write(tmp_path / "runs.csv", rows))
    with pytest.raises(ValueError, match="no results CSV"):
        report.readme_results(tmp_path / "nothing.csv")


def test_paired_difference_matches_a_hand_computation():
    rows = _rows(SCORES)
    d, se, n = report.paired_difference(rows, CARTPOLE, "PASTEL", "RDPS")
    diff = np.array(SCORES[(CARTPOLE, "PASTEL")]).ravel() - np.array(SCORES[(CARTPOLE, "RDPS")]).ravel()
    assert n == 4 and np.isclose(d, diff.mean()) and np.isclose(se, diff.std(ddof=1) / 2)
    with pytest.raises(ValueError, match="need >= 2 runs"):
        report.paired_difference(rows, CARTPOLE, "PASTEL", "PASTEL-EQ7")


def test_the_readme_command_rewrites_only_the_block(tmp_path):
    csv_path = _write(tmp_path / "runs.csv", _rows(SCORES))
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\nbefore\n{report.README_START}\nold 0.61\n{report.README_END}\nafter\n")
    assert report.main(["readme", "--csv", str(csv_path), "--readme", str(readme), "--check"]) == 1
    assert report.main(["readme", "--csv", str(csv_path), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# title\n\nbefore\n") and text.endswith(f"{report.README_END}\nafter\n")
    assert "0.61" not in text and _block(text) == report.readme_results(csv_path)
    assert report.main(["readme", "--csv", str(csv_path), "--readme", str(readme), "--check"]) == 0
    with pytest.raises(ValueError, match="needs the markers"):
        report.replace_results_block("no markers here", "block")


OUTSIDE = "SP" + "EC"  # the design document the project started from, which is not in the repository


def test_no_document_points_outside_the_repository():
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True)
    tracked = listed.stdout.split()
    assert tracked, "git ls-files listed nothing: run the tests inside the repository's checkout"
    suffixes = {".py", ".md", ".ipynb", ".sh", ".toml", ".txt", ".cfg", ".yml", ".yaml"}
    found = [
        path
        for path in tracked
        if Path(path).suffix in suffixes
        and (ROOT / path).exists()
        and OUTSIDE in (ROOT / path).read_text(errors="replace")
    ]
    assert not found, f"these files mention {OUTSIDE}, a document outside the repository: {found}"


def _make_api():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_api", ROOT / "scripts" / "make_api.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_api_md_is_generated_from_the_code():
    assert (ROOT / "docs" / "API.md").read_text() == _make_api().generate(), (
        "docs/API.md differs from the code's signatures and docstrings: run `python scripts/make_api.py`"
    )


def test_api_md_shows_signatures_as_written_in_the_source():
    from pastel_lite import estimates, experiments

    make_api = _make_api()
    assert make_api._signature(estimates.update) == (
        "(estimates: ArrayLike, f_a: ArrayLike, f_b: ArrayLike, o: float, alpha: float) -> np.ndarray"
    )
    # a default path under the repository is shown relative to it, the same on every machine
    assert "references: Path = Path('pastel_lite/data/references')" in make_api._signature(
        experiments.normalized_score
    )
    text = make_api.generate()
    for module in make_api.public_modules():
        assert f"## `pastel_lite.{module}`" in text
    assert "#### `best_known_scores`" in text and "#### `reference_bounds`" in text
    assert "(done)" not in text and "(issue " not in text


def test_the_readme_block_with_strongest_bounds_rescores_and_keeps_the_sweeps_beside(tmp_path):
    rows = _rows(SCORES)
    # bounds twice as wide above for every theta: every final score halves, the sweep's stay
    strongest = {env: {str(i): dict(v_min=0.0, v_max=2.0) for i in (0, 1)} for env in (CARTPOLE, POTHOLE)}
    block = report.readme_results(_write(tmp_path / "runs.csv", rows), strongest).replace("\n", " ")
    cart = np.array(SCORES[(CARTPOLE, "PASTEL")]).ravel()
    assert f"**{cart.mean() / 2:.4f} ± {cart.std(ddof=1) / 4:.4f}**" in block
    assert "normalised with the strongest known bounds" in block
    assert f"the same runs scored PASTEL {cart.mean():.4f} on CartPole" in block
    assert "0 of 24 runs are clipped" in block


def test_learning_curves_with_each_querys_utility_are_rescored_with_the_strongest_bounds(tmp_path):
    rows = [dict(r, curve_utility=json.dumps([r["score"] - 0.1, r["score"]])) for r in _rows(SCORES)]
    strongest = {env: {str(i): dict(v_min=0.0, v_max=2.0) for i in (0, 1)} for env in (CARTPOLE, POTHOLE)}
    path = _write(tmp_path / "runs.csv", rows)
    block = report.readme_results(path, strongest).replace("\n", " ")
    assert "The learning curves (`curves.md`, `curves.png`, the queries to 0.95 below) are scored" in block
    assert "PotholeWorld PASTEL never within 2" in block  # halved: 0.985 would have reached 0.95 at query 2
    with path.open(newline="") as handle:
        table = curves_table(rescored(list(csv.DictReader(handle)), strongest))
    pastel = next(line for line in table.splitlines() if line.startswith("| PotholeWorld-v0 | PASTEL |"))
    cells = [c.strip() for c in pastel.strip("|").split("|")]
    assert (cells[5], cells[-1]) == ("not within 2", "2")  # strongest bounds, then the sweep's
    legacy = report.readme_results(_write(tmp_path / "old.csv", _rows(SCORES)), strongest)
    assert "still scored with the sweep's reference bounds" in legacy.replace("\n", " ")


def test_a_curves_table_of_rescored_rows_names_the_methods_it_cannot_rescore():
    rows = [dict(r, curve_utility=json.dumps([r["score"] - 0.1, r["score"]])) for r in _rows(SCORES)]
    rows = [dict(r, curve_utility="") if r["method"] == "RDPS" else r for r in rows]
    rows = [{k: str(v) for k, v in r.items()} for r in rows]
    strongest = {env: {str(i): dict(v_min=0.0, v_max=2.0) for i in (0, 1)} for env in (CARTPOLE, POTHOLE)}
    table = curves_table(rescored(rows, strongest))
    assert "| PotholeWorld-v0 | PASTEL |" in table and "| PotholeWorld-v0 | RDPS |" not in table
    assert table.rstrip().endswith("(`curve_utility`): CartPole-v1 RDPS, PotholeWorld-v0 RDPS")
    line = lambda t: next(x for x in t.splitlines() if x.startswith("| CartPole-v1 | PASTEL |"))  # noqa: E731
    cell = lambda t: [c.strip() for c in line(t).strip("|").split("|")][6]  # noqa: E731
    assert cell(table) == cell(curves_table(rows))  # paired with a row it cannot rescore: both as written


def test_the_readme_states_what_the_committed_paper_grid_rows_add_up_to():
    """The README's "its 2,520 rows adding up to N s" for the committed rows is their seconds' sum."""
    import re

    from pastel_lite.experiment_config import ExperimentConfig
    from pastel_lite.runs import jobs_for
    from pastel_lite.runs_file import KEY_COLUMNS

    keys = {j.key for j in jobs_for("all", (CARTPOLE, POTHOLE), ExperimentConfig())}
    with open(RUNS, newline="") as f:
        rows = [r for r in csv.DictReader(f) if tuple(r[c] for c in KEY_COLUMNS) in keys]
    total = sum(float(r["seconds"]) for r in rows)
    readme = " ".join((ROOT / "README.md").read_text().split())
    claim = re.search(
        r"committed rows of the paper's grid come from .*? its ([\d,]+) rows adding up to ([\d,]+) s", readme
    )
    assert claim, "README.md no longer says what the committed paper grid's rows add up to"
    assert int(claim[1].replace(",", "")) == len(rows) == len(keys)
    assert int(claim[2].replace(",", "")) == round(total)
