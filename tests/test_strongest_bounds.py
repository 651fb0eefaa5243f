"""The strongest-bounds search: what it starts from, bounds no seed beats, resumable and atomic per theta."""

import json

import numpy as np
import pytest

from pastel_lite import strongest_bounds as sb
from pastel_lite.envs import POTHOLE
from pastel_lite.evolve import EvolveConfig
from pastel_lite.metric import score_features
from pastel_lite.pothole_solver import oracle_tree
from pastel_lite.runs_file import read_rows
from pastel_lite.tree_formats import from_json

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
