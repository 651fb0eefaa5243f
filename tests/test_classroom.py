"""The teacher's view of a class: statuses, posteriors and the class's tree, checked against the logs.

The example class in pastel_lite/data/classes/example is what scripts/make_class.py writes; these tests check
that `load_class` reports what the script did to each log, that a student's posterior equals an
independent `LabelingSession.resume`, and that the class's tree maximises the mean expected score
(recomputed here by hand). If the PASTEL loop changes, the logs no longer replay: regenerate them
with `.venv/bin/python scripts/make_class.py`.
"""

from __future__ import annotations

import collections
import dataclasses
import html
import importlib.util
import json
import shutil
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from pastel_lite.classroom import (
    STATUSES,
    ClassResults,
    Trail,
    load_class,
    posterior_of,
    read_student,
    replay_log,
)
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.pastel import PastelConfig, init_state, propose, step, weights
from pastel_lite.posterior import TOP
from pastel_lite.session import LabelingSession

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "pastel_lite" / "data" / "classes" / "example"
REGENERATE = "the example class is stale: regenerate it with .venv/bin/python scripts/make_class.py"


def _make_class():
    """Import scripts/make_class.py as a module."""
    spec = importlib.util.spec_from_file_location("make_class", ROOT / "scripts" / "make_class.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_class"] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


make_class = _make_class()
NAMES = {s.number: s.name for s in make_class.plan()}


@pytest.fixture(scope="module")
def results() -> ClassResults:
    return load_class(EXAMPLE, n_jobs=1)  # test_parallel_replay_gives_the_same_results checks n_jobs=2


@pytest.fixture(scope="module")
def manifest() -> dict:
    return json.loads((EXAMPLE / "manifest.json").read_text())


def _expected(entry: dict, n_queries: int) -> tuple[str, int | None]:
    """What make_class did to a log, as (status, answers that should replay)."""
    if entry["env_id"] != POTHOLE or entry["damage"] == "edited by hand":
        return "invalid", None
    answers = entry["answers"] - (entry["damage"] == "cut-off last line")
    return ("complete" if answers == n_queries else "incomplete"), answers


def _resumed(tmp_path: Path, name: str) -> LabelingSession:
    """`LabelingSession.resume` on a copy of an example log (resume may repair the file it reads)."""
    copy = tmp_path / f"{name}.jsonl"
    shutil.copyfile(EXAMPLE / copy.name, copy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the cut-off log warns that its last line was set apart
        return LabelingSession.resume(copy)


# --- the example class -------------------------------------------------------------------------


def test_every_log_has_the_status_make_class_gave_it(results, manifest):
    entries = manifest["students"]
    assert manifest["simulated"] is True and len(entries) == len(results.students) == 30
    for student, entry in zip(results.students, entries):
        status, answers = _expected(entry, manifest["n_queries"])
        assert (student.path.name, student.status) == (entry["file"], status), REGENERATE
        if answers is not None:
            assert student.answers == answers and student.n_queries == manifest["n_queries"]
    wanted = collections.Counter(_expected(e, manifest["n_queries"])[0] for e in entries)
    assert results.counts() == {s: wanted[s] for s in STATUSES}
    counted = [
        e["file"][: -len(".jsonl")] for e in entries if (_expected(e, manifest["n_queries"])[1] or 0) > 0
    ]
    assert [s.student for s in results.counted] == counted


def test_invalid_and_incomplete_logs_say_why(results, manifest):
    by_name = {s.student: s for s in results.students}
    edited, other = by_name[NAMES[make_class.EDITED]], by_name[NAMES[make_class.OTHER_ENV]]
    assert edited.status == "invalid" and "line 5" in edited.reason and edited.shares is None
    assert other.status == "invalid" and CARTPOLE in other.reason and other.tree is None
    assert (edited.env_id, other.env_id) == (POTHOLE, CARTPOLE)  # the edited log's header reads
    cut = by_name[NAMES[make_class.CUT_OFF]]
    assert cut.status == "incomplete" and "cut off" in cut.reason
    for student in results.students:
        assert bool(student.reason) == (student.status != "complete"), student
    table = results.table_html()
    assert table.count("<tr>") == len(results.students) + 1
    assert all(s.student in table and html.escape(s.reason) in table for s in results.students)


def test_posterior_equals_an_independent_resume(results, tmp_path):
    by_name = {s.student: s for s in results.students}
    for number in (1, 24):  # a complete log and one that stopped after two answers
        name = NAMES[number]
        session = _resumed(tmp_path, name)
        student = by_name[name]
        assert session.t == student.answers
        shares = weights(session.state) @ session.state.particles.directions
        np.testing.assert_allclose(student.shares, shares, rtol=1e-12, atol=1e-15)
        assert student.tree == session.recommendation()
        assert student.front == tuple(session.state.candidates[i] for i in session.state.front)
        session.close()


def test_class_tree_maximises_the_mean_expected_score_by_brute_force(results):
    counted = results.counted
    assert len(results.candidates) == len(set(results.candidates)) >= 2
    fronts = [set(s.front) for s in counted]
    assert all(any(tree in front for front in fronts) for tree in results.candidates)
    assert all(s.tree in set(s.front) for s in counted)  # every recommendation is a candidate
    by_hand = np.zeros((len(counted), len(results.candidates)))
    for i, s in enumerate(counted):
        for tree, f in zip(s.front, s.front_F):  # every session measured a tree alike
            np.testing.assert_array_equal(results.F[results.candidates.index(tree)], f)
        keep = np.argsort(-s.weights, kind="stable")[:TOP]
        w = s.weights[keep] / s.weights[keep].sum()
        for p, theta in enumerate(s.particles.thetas[keep]):
            v = results.F @ theta
            by_hand[i] += w[p] * (v - v.min()) / (v.max() - v.min())
    np.testing.assert_allclose(results.scores, by_hand, rtol=1e-9, atol=1e-12)
    means = [
        sum(by_hand[i, j] for i in range(len(counted))) / len(counted) for j in range(len(results.candidates))
    ]
    best = max(range(len(means)), key=lambda j: (means[j], -j))
    assert results.class_index == best and results.class_tree == results.candidates[best]


def test_agreement_similarity_and_order(results):
    n = len(results.counted)
    for s in range(n):
        for r in range(n):
            tree = results.counted[r].tree
            assert results.agreement[s, r] == results.scores[s, results.candidates.index(tree)]
    lean = results.shares - 0.25
    cosine = lean[0] @ lean[1] / np.linalg.norm(lean[0]) / np.linalg.norm(lean[1])
    assert results.similarity[0, 1] == pytest.approx(cosine)
    np.testing.assert_allclose(results.similarity, results.similarity.T)
    np.testing.assert_allclose(np.diag(results.similarity), 1.0)
    assert sorted(results.order()) == list(range(n))
    np.testing.assert_allclose(results.shares.sum(axis=1), 1.0)
    spread = results.spread()
    assert spread["return"]["max"] == results.shares[:, 0].max()


def test_the_example_class_is_what_make_class_writes(tmp_path):
    students = {s.number: s for s in make_class.plan()}
    numbers = sorted(make_class.STOPPED)[:3]  # the shortest logs, to keep this quick
    for number in numbers:
        path = make_class.write_log(students[number], tmp_path)
        assert path.read_bytes() == (EXAMPLE / path.name).read_bytes(), REGENERATE
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{NAMES[n]}.jsonl" for n in numbers)


def test_the_plan_is_deterministic_and_labelled_simulated():
    plan = make_class.plan()
    assert plan == make_class.plan() and plan != make_class.plan(seed=1)
    assert len(plan) == 30 and all(s.name.startswith("simulated-") for s in plan)
    sizes = collections.Counter(s.group for s in plan if s.env_id == POTHOLE and not s.damage)
    assert sum(sizes.values()) == 27 and set(sizes) == set(make_class.GROUPS)
    assert (EXAMPLE / "README.txt").read_text().startswith("SIMULATED CLASS")
    for s in plan:
        np.testing.assert_allclose(sum(s.theta), 1.0)


# --- bad input ---------------------------------------------------------------------------------


def _lines(name: str) -> list[str]:
    return (EXAMPLE / f"{name}.jsonl").read_text().splitlines(keepends=True)


def test_bad_logs_are_reported_with_a_reason_and_never_raise(tmp_path):
    good = _lines("simulated-student-01")
    tampered = [json.loads(line) for line in good]
    tampered[3]["pair"] = [0, 1]
    extra = json.loads(good[-1]) | {"t": len(good)}
    files = {
        "garbage": "not json\n",
        "empty": "",
        "binary": b"\x00\xff\xfe\n",
        "header-only": good[0],
        "tampered": "".join(json.dumps(r) + "\n" for r in tampered),
        "too-many": "".join(good) + json.dumps(extra) + "\n",
        "good": "".join(good),
    }
    for name, text in files.items():
        path = tmp_path / f"{name}.jsonl"
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
    (tmp_path / "folder.jsonl").mkdir()  # not a file: skipped
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    results = load_class(tmp_path, n_jobs=1)
    got = {s.student: s for s in results.students}
    assert set(got) == set(files)
    for name in ("garbage", "empty", "binary", "tampered", "too-many"):
        assert got[name].status == "invalid" and got[name].reason, name
    assert "replaying proposes" in got["tampered"].reason and "answer 3" in got["tampered"].reason
    assert "13 answers" in got["too-many"].reason
    header_only = got["header-only"]
    assert (header_only.status, header_only.answers, header_only.counted) == ("incomplete", 0, False)
    assert [s.student for s in results.counted] == ["good"] and results.class_tree == got["good"].tree
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before  # read-only: nothing changed, no lock or .damaged file left


def test_load_class_refuses_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="is not a folder"):
        load_class(tmp_path / "missing")
    with pytest.raises(ValueError, match=r"no \*\.jsonl session logs"):
        load_class(tmp_path)
    shutil.copyfile(EXAMPLE / "simulated-student-24.jsonl", tmp_path / "a.jsonl")
    with pytest.raises(ValueError, match="n_jobs must be at least 1"):
        load_class(tmp_path, n_jobs=0)
    with pytest.raises(ValueError, match="unknown env id"):
        load_class(tmp_path, env_id="Nope-v0")


def _first_answers(name: str, n: int, path: Path) -> Path:
    """Write the header and first `n` answers of an example log to `path` (a shorter, valid log)."""
    path.write_text("".join(_lines(name)[: n + 1]))
    return path


def test_env_id_picks_which_logs_count(tmp_path):
    _first_answers(NAMES[24], 2, tmp_path / "pothole.jsonl")
    _first_answers(NAMES[make_class.OTHER_ENV], 2, tmp_path / "cartpole.jsonl")
    assert load_class(tmp_path, n_jobs=1).env_id == CARTPOLE  # one log each: ENV_IDS order breaks the tie
    _first_answers(NAMES[11], 1, tmp_path / "pothole2.jsonl")
    pothole = load_class(tmp_path, n_jobs=1)
    assert pothole.env_id == POTHOLE
    statuses = {s.student: s.status for s in pothole.students}
    assert statuses == {"cartpole": "invalid", "pothole": "incomplete", "pothole2": "incomplete"}
    assert CARTPOLE in next(s for s in pothole.students if s.student == "cartpole").reason
    cart = load_class(tmp_path, env_id=CARTPOLE, n_jobs=1)
    assert [(s.student, s.status) for s in cart.counted] == [("cartpole", "incomplete")]
    assert POTHOLE in next(s for s in cart.students if s.student == "pothole").reason


@pytest.mark.integration
def test_parallel_replay_gives_the_same_results(tmp_path):
    for n, name in [(3, "a"), (5, "b"), (2, "c")]:
        _first_answers(NAMES[1], n, tmp_path / f"{name}.jsonl")
    _first_answers(NAMES[2], 3, tmp_path / "d.jsonl")
    one, two = load_class(tmp_path, n_jobs=1), load_class(tmp_path, n_jobs=2)
    assert [s.student for s in one.students] == [s.student for s in two.students] == ["a", "b", "c", "d"]
    assert one.candidates == two.candidates and one.class_index == two.class_index
    # Equal to rounding: on numpy 1.26 (make test-min) a worker's BLAS sums differ by ~4e-16.
    np.testing.assert_allclose(one.scores, two.scores, rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.shares, two.shares, rtol=0, atol=1e-12)


def test_a_trail_reuses_states_without_changing_the_replay(tmp_path):
    short, long = (_first_answers(NAMES[1], n, tmp_path / f"{n}.jsonl") for n in (3, 5))
    trail = Trail()
    replay_log(short, POTHOLE, trail)
    reused = list(trail.states)
    state, _ = replay_log(long, POTHOLE, trail)
    assert len(trail.states) == 6 and all(a is b for a, b in zip(reused, trail.states))  # shared start
    alone, _ = replay_log(long, POTHOLE)
    assert alone.candidates == state.candidates
    np.testing.assert_array_equal(weights(alone), weights(state))
    other, _ = replay_log(_first_answers(NAMES[2], 3, tmp_path / "other.jsonl"), POTHOLE, trail)
    np.testing.assert_array_equal(weights(other), weights(replay_log(tmp_path / "other.jsonl")[0]))


def test_a_run_without_a_posterior_gets_one_that_forgets_and_skips_as_the_loop_does():
    config = dataclasses.replace(
        PastelConfig.quick(), selection="cosine", recommendation="vote", forget=0.8, n_queries=4
    )
    state = init_state(POTHOLE, config, seed=3)
    for o in (1.0, None, 0.0, 1.0):  # the second question skipped
        state = step(state, propose(state), o)
    assert state.particles is None
    particles, w = posterior_of(state)
    log_w = np.zeros(len(particles))
    for record in state.history:  # by hand: a skip adds nothing, the answer of query t counts 0.8**(4 - t)
        if np.isnan(record.answer):
            continue
        z = particles.thetas @ (state.F[record.pair[0]] - state.F[record.pair[1]])
        log_p, log_q = -np.logaddexp(0, -z), -np.logaddexp(0, z)
        log_w += 0.8 ** (state.t - record.t) * (record.answer * log_p + (1 - record.answer) * log_q)
    by_hand = np.exp(log_w - log_w.max()) / np.exp(log_w - log_w.max()).sum()
    np.testing.assert_allclose(w, by_hand, rtol=1e-6, atol=1e-12)
    steady = posterior_of(dataclasses.replace(state, config=dataclasses.replace(config, forget=1.0)))[1]
    assert not np.allclose(w, steady)  # forgetting changed the weights


def test_a_log_without_a_posterior_gets_one_from_its_answers():
    student = read_student(ROOT / "pastel_lite" / "data" / "sessions" / "example-PotholeWorld-v0.jsonl")
    state, _ = replay_log(student.path)
    assert state.particles is None and student.answers == state.t > 0
    particles, w = posterior_of(state)
    log_w = np.zeros(len(particles))
    for record in state.history:  # Bradley-Terry likelihood of each answer, by hand
        z = particles.thetas @ (state.F[record.pair[0]] - state.F[record.pair[1]])
        log_p, log_q = -np.logaddexp(0, -z), -np.logaddexp(0, z)  # log sigmoid(z), log(1 - sigmoid(z))
        log_w += record.answer * log_p + (1 - record.answer) * log_q
    by_hand = np.exp(log_w - log_w.max()) / np.exp(log_w - log_w.max()).sum()
    np.testing.assert_allclose(w, by_hand, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(student.shares, by_hand @ particles.directions)
