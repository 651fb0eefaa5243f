"""The strongest-bounds search: what it starts from, bounds no seed beats, resumable and atomic per theta."""

import json
import shutil

import numpy as np
import pytest

from pastel_lite import strongest_bounds as sb
from pastel_lite.envs import POTHOLE
from pastel_lite.evolve import EvolveConfig
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.json_cache import save_json
from pastel_lite.metric import score_features
from pastel_lite.pothole_solver import oracle_tree
from pastel_lite.runs_file import read_rows
from pastel_lite.tree_formats import from_json
from pastel_lite.trees import Leaf

TINY = sb.SearchSettings(restarts=3, ea=EvolveConfig(population=6, elitism=2, generations=1), keep=2)


@pytest.fixture(scope="module")
def seeds():
    return sb.seed_trees(POTHOLE)


def test_the_search_starts_from_every_tree_a_committed_run_chose(seeds):
    trees, labels = seeds
    assert len(trees) == len(labels) == len(set(trees))
    chosen = {from_json(r["tree"]) for r in read_rows(sb.RESULTS / "runs.csv") if r["env"] == POTHOLE}
    assert chosen <= set(trees)
    assert labels[trees.index(oracle_tree())] in ("exact solver's optimum", "Π0") or oracle_tree() in chosen
    assert {"Π0", "VIPER", "corner tree"} <= set(labels)


def test_no_seed_and_no_committed_bound_beats_the_searched_bounds(seeds):
    trees, labels = seeds
    entry = sb.search_theta(POTHOLE, 5, trees, labels, TINY)
    theta = np.asarray(entry["theta"])
    v = score_features(POTHOLE, trees) @ theta
    assert entry["v_max"] >= v.max() and entry["v_min"] <= v.min()
    assert score_features(POTHOLE, [from_json(entry["tree_max"])]) @ theta == pytest.approx(entry["v_max"])
    committed = json.loads((sb.REFERENCES / f"{POTHOLE}.json").read_text())["entries"]["5"]
    assert entry["v_max"] >= committed["v_max"] and entry["v_min"] <= committed["v_min"]
    assert entry == sb.search_theta(POTHOLE, 5, trees, labels, TINY) | {"cpu_seconds": entry["cpu_seconds"]}


def test_a_rerun_skips_saved_thetas_and_a_budget_of_zero_starts_none(tmp_path, monkeypatch):
    first = sb.ensure_strongest(POTHOLE, tmp_path, TINY, thetas=[3, 4], jobs=1, progress=False)
    assert sorted(first) == ["3", "4"]
    saved = json.loads(sb.strongest_path(tmp_path, POTHOLE).read_text())
    assert saved["settings"] == TINY.settings() and sorted(saved["entries"]["thetas"]) == ["3", "4"]

    def refuse(*args, **kwargs):
        raise AssertionError("a saved theta was searched again")

    monkeypatch.setattr(sb, "search_theta", refuse)
    assert sb.ensure_strongest(POTHOLE, tmp_path, TINY, thetas=[3, 4], jobs=1, progress=False) == first
    assert sb.ensure_strongest(POTHOLE, tmp_path, TINY, thetas=[5], jobs=1, hours=0, progress=False) == first
    other = sb.SearchSettings(restarts=2, ea=TINY.ea, keep=2)  # other settings: another search
    with pytest.raises(AssertionError, match="searched again"):
        sb.ensure_strongest(POTHOLE, tmp_path, other, thetas=[3], jobs=1, progress=False)


def test_sharing_lets_one_thetas_tree_set_anothers_bound(seeds):
    trees, labels = seeds
    a = sb.search_theta(POTHOLE, 0, trees, labels, TINY)
    b = sb.search_theta(POTHOLE, 34, trees, labels, TINY)
    weak = dict(b, v_max=-1.0, v_min=9.0)  # as if theta 34's search had found nothing
    shared = sb.share_trees(POTHOLE, {"0": a, "34": weak}, TINY)
    assert shared["0"] == a  # nothing shared beats a bound found by its own search's trees
    assert shared["34"]["v_max"] > -1.0 and shared["34"]["v_min"] < 9.0
    assert shared["34"]["found_max"] in ("theta 0's search", "theta 34's search")


def test_the_search_starts_from_the_exact_solvers_lanes_for_every_preference(seeds):
    trees, labels = seeds
    solved, names = sb.solver_trees(POTHOLE)
    assert len(solved) == len(names) == len(set(names)) == 2 * len(true_preferences())
    assert names[25] == "exact solver's lanes for +theta 25"
    assert names[35 + 25] == "exact solver's lanes for -theta 25"
    assert set(solved) <= set(trees)
    assert sum(label.startswith("exact solver's lanes for") for label in labels) >= 1
    assert sb.solver_trees("CartPole-v1") == ([], [])


def test_offering_the_runs_trees_raises_only_the_bounds_they_beat(tmp_path):
    entry = sb.search_theta(POTHOLE, 25, [Leaf(0), Leaf(1)], ["leaf", "leaf"], TINY)
    thetas = true_preferences()
    others = {str(i): dict(entry, theta=list(thetas[i]), v_max=9.0, v_min=-9.0) for i in range(len(thetas))}
    others["25"] = entry  # only theta 25 is weak: its search saw two leaves and one generation
    key = sb.SearchSettings().settings()
    save_json(sb.strongest_path(tmp_path, POTHOLE), key, dict(thetas=others, shared=True))
    (tmp_path / "results").mkdir()
    shutil.copy(sb.RESULTS / "runs.csv", tmp_path / "results" / "runs.csv")
    entries, moved = sb.offer_runs(POTHOLE, tmp_path, tmp_path / "results")
    assert moved >= 1
    assert entries["25"]["v_max"] > entry["v_max"]
    assert entries["25"]["found_max"].startswith(("exact solver's lanes", "PASTEL", "RDPS", "VIPER"))
    assert all(entries[k] == others[k] for k in others if k != "25")
    assert sb.load_strongest(tmp_path)[POTHOLE]["25"]["v_max"] == entries["25"]["v_max"]
    assert sb.offer_runs(POTHOLE, tmp_path, tmp_path / "results")[1] == 0  # nothing left to beat


def test_offering_refuses_an_unfinished_search(tmp_path):
    with pytest.raises(ValueError, match="not a complete search"):
        sb.offer_runs(POTHOLE, tmp_path)
