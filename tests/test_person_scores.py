"""Scores of the people the features cannot describe: known trees, the hidden feature, the satisficer."""

import json
import shutil

import numpy as np
import pytest

from pastel_lite import person_scores as ps, seeding
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.experiment_grid import own_scored, true_preferences
from pastel_lite.experiments import RESULTS
from pastel_lite.json_cache import REFERENCES, load_json, save_json
from pastel_lite.metric import score_features
from pastel_lite.people_table import people_table
from pastel_lite.population import load_population
from pastel_lite.rescoring import rescored
from pastel_lite.rollout import rollout_policy
from pastel_lite.runs_file import KEY_COLUMNS, read_rows, write_rows
from pastel_lite.strongest_bounds import SearchSettings, load_strongest, strongest_path
from pastel_lite.tree_formats import from_json
from pastel_lite.trees import Leaf, Split, act
from pastel_lite.users import LexicographicUser


def test_known_trees_are_every_kept_tree_once_in_a_fixed_order():
    known = ps.known_trees(POTHOLE)
    assert len(set(known)) == len(known)
    entries = load_strongest()[POTHOLE]
    for entry in entries.values():
        assert from_json(entry["tree_max"]) in known and from_json(entry["tree_min"]) in known
    assert set(load_population(POTHOLE).trees) <= set(known)
    assert known[0] == from_json(entries["0"]["tree_max"])
    with pytest.raises(ValueError, match="unknown env"):
        ps.known_trees("MountainCar-v0")


def test_the_hidden_feature_on_potholeworld_is_the_middle_lane_share():
    np.testing.assert_array_equal(ps.hidden_feature([Leaf(1), Leaf(0), Leaf(2)], POTHOLE), [1.0, 0.0, 0.0])
    half = Split(0, 25.0, Leaf(1), Leaf(0))  # the middle lane for the first half of the 50-long road
    assert 0.2 < ps.hidden_feature([half], POTHOLE)[0] < 0.8


def test_the_hidden_feature_on_cartpole_is_the_plain_mean_distance_from_the_centre():
    trees = [Split(2, 0.0, Leaf(0), Leaf(1)), Split(3, 0.0, Leaf(0), Leaf(1)), Leaf(0)]
    for tree in trees:
        _, states = rollout_policy(
            lambda obs, t=tree: act(t, obs), CARTPOLE, ps.HIDDEN_EPISODES, seeding.HIDDEN_SEED, True
        )
        plain = 1.0 - np.mean(np.abs(states[:, 0].astype(float))) / 2.4
        assert ps.hidden_feature([tree], CARTPOLE)[0] == pytest.approx(plain, abs=1e-12)
    ps._HIDDEN.clear()  # one batch of all three gives what three batches of one gave
    together = ps.hidden_feature(trees[::-1], CARTPOLE)[::-1]
    ps._HIDDEN.clear()
    np.testing.assert_allclose(together, [ps.hidden_feature([t], CARTPOLE)[0] for t in trees], atol=1e-12)
    assert ((0.0 <= together) & (together <= 1.0)).all()


def test_the_lexicographic_preference_is_its_answer_row_by_row():
    rng = np.random.default_rng(0)
    person = LexicographicUser([(0, 0.5), (2, 0.3)], last=1)
    a, B = rng.uniform(size=4), rng.uniform(size=(200, 4))
    B[:20, 1] = a[1]  # some ties on the last feature
    np.testing.assert_array_equal(person.preference(a, B), [person.answer(a, b) for b in B])
    with pytest.raises(ValueError, match="same length"):
        person.preference(a, B[:, :2])


def test_the_satisficer_takes_thetas_priorities_and_the_best_known_bar():
    theta = true_preferences()[5]  # (0, 0.25, 0, 0.75): coverage first, then simplicity
    person = ps.satisficer(POTHOLE, theta, 0.9)
    best = score_features(POTHOLE, ps.known_trees(POTHOLE)).max(axis=0)
    assert person.rules == [(3, pytest.approx(0.9 * best[3]))] and person.last == 1
    tied = ps.satisficer(POTHOLE, np.full(4, 0.25), 0.9)  # ties in theta: the lower index first
    assert [f for f, _ in tied.rules] == [0] and tied.last == 1


def test_the_satisficers_score_is_the_share_of_known_trees_it_beats():
    theta = true_preferences()[12]
    trees = [Leaf(0), Split(0, 40.0, Leaf(2), Leaf(1))]
    share, raw, bounds, utility = ps.own_score("satisficer", 0.9, POTHOLE, theta, trees)
    person = ps.satisficer(POTHOLE, theta, 0.9)
    known = score_features(POTHOLE, ps.known_trees(POTHOLE))
    for f, s in zip(score_features(POTHOLE, trees), share):
        assert s == pytest.approx(np.mean([person.answer(f, g) for g in known]))
    assert bounds == dict(v_min=0.0, v_max=1.0) and (raw == share).all() and (utility == share).all()


def test_the_hidden_score_runs_from_the_worst_to_the_best_known_tree():
    theta = true_preferences()[20]
    known = list(ps.known_trees(POTHOLE))
    u = ps.hidden_utilities(POTHOLE, theta, 0.5, known)
    best, worst = known[int(np.argmax(u))], known[int(np.argmin(u))]
    clipped, raw, bounds, utility = ps.own_score("hidden", 0.5, POTHOLE, theta, [worst, best, Leaf(1)])
    np.testing.assert_allclose(raw[:2], [0.0, 1.0])
    assert bounds == dict(v_min=u.min(), v_max=u.max()) and utility[1] == u.max()
    f = score_features(POTHOLE, [Leaf(1)])[0]
    assert utility[2] == pytest.approx(f @ theta + 0.5 * 1.0)  # Leaf(1) drives the middle lane only
    with pytest.raises(ValueError, match="no own score"):
        ps.own_score("lapse", 0.1, POTHOLE, theta, [Leaf(1)])


def _row(method, regime, theta_index, seed, score, **extra):
    theta = ",".join(f"{x:g}" for x in true_preferences()[theta_index])
    return dict(
        env=POTHOLE, method=method, regime=regime, theta_index=str(theta_index), seed=str(seed), theta=theta,
        score=str(score), utility=str(score), clipped="0", curve="[0.5]", cosine="[]", v_min="0", v_max="1",
        f0="1.0", f1="0.5", f2="0.0", f3="0.0", **extra,
    )  # fmt: skip


def test_rescoring_keeps_an_own_scored_row_and_adds_its_score_under_theta():
    assert own_scored("hidden") and own_scored("satisficer") and not own_scored("drift")
    rows = [_row("PASTEL", "hidden", 34, 0, 0.7), _row("PASTEL", "beta10", 34, 0, 0.7)]
    bounds = {POTHOLE: {"34": dict(v_min=0.0, v_max=2.0)}}  # theta 34 = (1, 0, 0, 0)
    hidden, plain = rescored(rows, bounds)
    assert hidden["score"] == "0.7" and float(hidden["score_theta"]) == 0.5 and "score_sweep" not in hidden
    assert float(plain["score"]) == 0.35 and plain["score_sweep"] == "0.7"


def test_the_people_table_has_the_own_scored_people_apart():
    rows = [
        _row("PASTEL", "satisficer", t, 0, s, score_theta=str(q))
        for t, s, q in ((0, 0.9, 0.8), (1, 0.7, 0.6))
    ]
    rows += [_row("RDPS", "satisficer", t, 0, s) for t, s in ((0, 0.5), (1, 0.6))]
    rows += [_row("PASTEL", "beta10", t, 0, s) for t, s in ((0, 1.0), (1, 0.9))]
    table = people_table(rows)
    head, own = table.split("## People the features cannot describe")
    assert "90 % of the best" not in head
    line = next(line for line in own.splitlines() if "90 % of the best" in line)
    assert "| 0.8000 ± 0.1000 | – | 0.5500 ± 0.0500 | – | 2/2 |" in line
    assert "| +0.2500 ± 0.1500 | -0.2500 ± 0.0500 |" in line  # PASTEL - RDPS; under theta - PASTEL at beta 10
    unscored = [{k: v for k, v in r.items() if k != "score_theta"} for r in rows]  # no bounds to rescore with
    line = next(line for line in people_table(unscored).splitlines() if "90 % of the best" in line)
    assert line.endswith("| +0.2500 ± 0.1500 | – |")  # never its own score against a score under theta


def test_a_hidden_taste_row_is_rescored_only_with_hidden_bounds_of_its_weight():
    row = _row("PASTEL", "hidden", 34, 0, 0.7, curve_utility="[0.5, 1.5]")  # utility 0.7, f0 = 1
    theta_bounds = dict(v_min=0.0, v_max=2.0)  # theta 34 = (1, 0, 0, 0): 0.5 under theta alone
    hidden = dict(weight=0.5, v_min=0.5, v_max=0.9)
    (new,) = rescored([row], {POTHOLE: {"34": dict(theta_bounds, hidden=hidden)}})
    assert float(new["score"]) == pytest.approx(0.5) and new["clipped"] == "0"
    assert (new["score_sweep"], new["v_min_sweep"], new["v_max_sweep"]) == ("0.7", "0", "1")
    assert (float(new["v_min"]), float(new["v_max"])) == (0.5, 0.9) and float(new["score_theta"]) == 0.5
    assert json.loads(new["curve"]) == [0.0, 1.0] and new["curve_sweep"] == "[0.5]"
    (beaten,) = rescored([row], {POTHOLE: {"34": dict(theta_bounds, hidden=dict(hidden, v_max=0.6))}})
    assert beaten["clipped"] == "1" and float(beaten["raw_score"]) == pytest.approx(2.0)
    for other in (  # another weight's bounds, or a satisficer: the row keeps its own score
        rescored([row], {POTHOLE: {"34": dict(theta_bounds, hidden=dict(hidden, weight=0.25))}})[0],
        rescored(
            [_row("PASTEL", "satisficer", 34, 0, 0.7)], {POTHOLE: {"34": dict(theta_bounds, hidden=hidden)}}
        )[0],
    ):
        assert other["score"] == "0.7" and "score_sweep" not in other and float(other["score_theta"]) == 0.5


def test_offer_hidden_bounds_the_hidden_taste_by_the_known_trees_and_the_runs_trees(tmp_path):
    references, results = tmp_path / "references", tmp_path / "results"
    references.mkdir()
    results.mkdir()
    with pytest.raises(ValueError, match="not a complete search"):
        ps.offer_hidden(POTHOLE, references, results)
    shutil.copy(strongest_path(REFERENCES, POTHOLE), references)
    _without_hidden(references)  # the offer keeps the trees held hidden bounds: start with none
    row = _committed_row(THETA_31_RUN)
    write_rows(results / "runs.csv", [row])
    tree = from_json(row["tree"])
    known = list(ps.known_trees(POTHOLE))
    before = load_strongest(references)[POTHOLE]
    entries, moved = ps.offer_hidden(POTHOLE, references, results)
    assert moved >= 1 and entries == load_strongest(references)[POTHOLE]  # saved
    for k, e in entries.items():
        u = ps.hidden_utilities(POTHOLE, np.array(e["theta"]), 0.5, known + [tree])
        h = e["hidden"]
        assert (h["weight"], h["v_min"], h["v_max"]) == (0.5, u.min(), u.max()), k
        assert h["found_max"] == ("known tree" if u[:-1].max() >= u[-1] else THETA_31_LABEL)
        assert (
            ps.hidden_utilities(POTHOLE, np.array(e["theta"]), 0.5, [from_json(h["tree_max"])])[0] == u.max()
        )
        own = {name: v for name, v in before[k].items() if name != "hidden"}
        assert {name: v for name, v in e.items() if name != "hidden"} == own, k  # theta's bounds untouched
    assert entries["31"]["hidden"]["found_max"].startswith("PASTEL-EQ7 run")
    theta = np.array(entries["31"]["theta"])
    assert entries["31"]["hidden"]["v_max"] > ps.hidden_utilities(POTHOLE, theta, 0.5, known).max()


THETA_31_RUN = (POTHOLE, "PASTEL-EQ7", "beta10", "31", "1")
"""A committed run whose tree beats every known tree for the hidden taste of theta 31 (after a rerun
changes the committed trees, pick another: the best committed tree for it that beats the known ones)."""
THETA_31_LABEL = "PASTEL-EQ7 run (beta10, theta 31, seed 1)"
"""How the strongest-bounds file credits `THETA_31_RUN`'s tree."""


def _committed_row(key):
    """The committed runs.csv row of `key` (its `KEY_COLUMNS`, as strings)."""
    return next(r for r in read_rows(RESULTS / "runs.csv") if tuple(r[c] for c in KEY_COLUMNS) == key)


def _without_hidden(references):
    """Drop every hidden-taste entry from the PotholeWorld strongest-bounds file in `references`."""
    path, key = strongest_path(references, POTHOLE), SearchSettings().settings()
    doc = load_json(path, key)
    thetas = {k: {n: v for n, v in e.items() if n != "hidden"} for k, e in doc["thetas"].items()}
    save_json(path, key, dict(doc, thetas=thetas))


def test_offer_hidden_keeps_a_bound_whose_tree_no_run_chooses_any_more(tmp_path):
    """A rerun whose runs stop choosing the tree that set a hidden bound leaves the bound where it is."""
    references, results, empty = tmp_path / "references", tmp_path / "results", tmp_path / "empty"
    for folder in (references, results, empty):
        folder.mkdir()
    shutil.copy(strongest_path(REFERENCES, POTHOLE), references)
    _without_hidden(references)
    row = _committed_row(THETA_31_RUN)  # its tree sets theta 31's hidden v_max
    write_rows(results / "runs.csv", [row])
    write_rows(empty / "runs.csv", [])
    with_run, _ = ps.offer_hidden(POTHOLE, references, results)
    saved = strongest_path(references, POTHOLE).read_bytes()
    assert with_run["31"]["hidden"]["found_max"] == THETA_31_LABEL
    without, moved = ps.offer_hidden(POTHOLE, references, empty)  # no run chose anything
    assert without == with_run and strongest_path(references, POTHOLE).read_bytes() == saved
    assert moved >= 1  # the held tree still counts as one beyond the known trees
    known = list(ps.known_trees(POTHOLE))
    theta = np.array(without["31"]["theta"])
    assert without["31"]["hidden"]["v_max"] > ps.hidden_utilities(POTHOLE, theta, 0.5, known).max()
