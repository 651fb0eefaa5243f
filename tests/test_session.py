"""LabelingSession: the answer log, exact resume, undo, damaged and foreign logs, a killed process."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from pastel_lite.data_files import shipped
from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.pastel import PastelConfig
from pastel_lite.session import SCHEMA_VERSION, Answer, LabelingSession, left_is_a, read_log
from pastel_lite.tree_formats import from_json
from pastel_lite.trees import Leaf, Split

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=4)


def lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def assert_same_session(a: LabelingSession, b: LabelingSession) -> None:
    assert (a.t, a.pair_index, a.pair) == (b.t, b.pair_index, b.pair)
    assert np.array_equal(a.state.estimates, b.state.estimates)
    assert a.state.candidates == b.state.candidates
    assert np.array_equal(a.state.F, b.state.F)
    assert a.recommendation() == b.recommendation()


@pytest.fixture
def session(tmp_path: Path) -> LabelingSession:
    return LabelingSession(POTHOLE, tmp_path / "s.jsonl", seed=3, config=CONFIG)


@pytest.mark.parametrize(
    "choice, is_a, o",
    [
        ("left", True, 1.0),
        ("left", False, 0.0),
        ("right", True, 0.0),
        ("right", False, 1.0),
        ("same", True, 0.5),
        ("same", False, 0.5),
    ],
)
def test_choice_is_relative_to_display_order(choice: str, is_a: bool, o: float) -> None:
    assert Answer(1, (0, 1), Leaf(0), Leaf(1), is_a, choice, 0.0).o == o


def test_answer_record_round_trips() -> None:
    tree = Split(0, 12.5, Leaf(0), Leaf(2))
    answer = Answer(2, (5, 3), tree, Leaf(1), False, "right", 1234.5)
    assert Answer.from_record(json.loads(json.dumps(answer.to_record(POTHOLE)))) == answer


def test_display_coin_is_deterministic_and_uses_both_sides() -> None:
    coins = [left_is_a(7, t) for t in range(40)]
    assert coins == [left_is_a(7, t) for t in range(40)]
    assert 8 < sum(coins) < 32
    assert [left_is_a(0, t) for t in range(40)] != coins


def test_answer_is_on_disk_before_the_next_pair(session: LabelingSession) -> None:
    header = lines(session.log_path)[0]
    assert (header["env_id"], header["seed"], header["version"]) == (POTHOLE, 3, SCHEMA_VERSION)
    written = json.loads(json.dumps(dataclasses.asdict(CONFIG)))
    for late in ("group_rebuild", "fringe", "theta_labels"):  # 0: left out, as before the fields existed
        del written["evolve"][late]
    del written["forget"]
    assert header["config"] == written
    left, right = session.pair
    index = session.pair_index
    session.answer("left")
    (record,) = lines(session.log_path)[1:]
    assert from_json(json.dumps(record["left"])) == left and from_json(json.dumps(record["right"])) == right
    assert record["choice"] == "left" and record["t"] == 1
    a_is_left = record["left_is"] == "a"
    assert tuple(record["pair"]) == (index if a_is_left else index[::-1])
    assert record["o"] == (1.0 if a_is_left else 0.0)
    assert session.t == 1 and session.history[0].choice == "left"
    assert session.state.history[0].answer == record["o"]


def test_resume_equals_original(session: LabelingSession) -> None:
    for choice in ("left", "right", "same"):
        session.answer(choice)
    resumed = LabelingSession.resume(session.log_path, env_id=POTHOLE)
    assert_same_session(resumed, session)
    assert resumed.history == session.history and resumed.dropped == ""
    assert resumed.config == CONFIG  # rebuilt from the header's nested dict


def test_speculation_gives_the_same_session(session: LabelingSession, tmp_path: Path) -> None:
    fast = LabelingSession(POTHOLE, tmp_path / "fast.jsonl", seed=3, config=CONFIG, speculate=True)
    for pause, choice in [(0.0, "left"), (0.3, "right"), (0.0, "same")]:
        time.sleep(pause)  # answer before / after the speculative steps are done
        fast.answer(choice)
        session.answer(choice)
        assert_same_session(fast, session)
    fast.undo()
    session.undo()
    assert_same_session(fast, session)
    assert_same_session(LabelingSession.resume(fast.log_path, speculate=True), session)


def test_undo_returns_to_the_previous_pair_then_answers_again(session: LabelingSession) -> None:
    session.answer("left")
    before = (session.pair_index, session.state.estimates.copy())
    session.answer("right")
    session.undo()
    assert (session.t, session.pair_index) == (1, before[0])
    assert np.array_equal(session.state.estimates, before[1])
    assert [r["choice"] for r in lines(session.log_path)[1:]] == ["left"]
    session.answer("same")
    assert [r["choice"] for r in lines(session.log_path)[1:]] == ["left", "same"]
    assert_same_session(LabelingSession.resume(session.log_path), session)


def test_undo_without_answers_and_answers_after_the_end(session: LabelingSession) -> None:
    with pytest.raises(ValueError, match="nothing to undo"):
        session.undo()
    with pytest.raises(ValueError, match="choice must be one of"):
        session.answer("both")
    for _ in range(CONFIG.n_queries):
        session.answer("left")
    assert session.done and session.pair is None and session.pair_features is None
    with pytest.raises(ValueError, match="session is done"):
        session.answer("left")
    session.undo()
    assert not session.done and session.t == CONFIG.n_queries - 1


def test_a_cut_off_last_line_is_dropped_with_a_warning(session: LabelingSession) -> None:
    session.answer("left")
    session.answer("right")
    with open(session.log_path, "a") as fh:
        fh.write('{"type": "answer", "t": 3, "pa')
    with pytest.warns(UserWarning, match="line 4 is cut off.*moved the rest"):
        resumed = LabelingSession.resume(session.log_path)
    assert resumed.dropped == '{"type": "answer", "t": 3, "pa'
    assert_same_session(resumed, session)
    resumed.answer("same")  # the damaged tail is gone from the file, so the log stays valid
    assert [r["choice"] for r in lines(session.log_path)[1:]] == ["left", "right", "same"]


def test_foreign_newer_and_garbage_logs_are_refused(session: LabelingSession, tmp_path: Path) -> None:
    session.answer("left")
    with pytest.raises(ValueError, match=f"is a session for '{POTHOLE}', not '{CARTPOLE}'"):
        LabelingSession.resume(session.log_path, env_id=CARTPOLE)
    records = lines(session.log_path)
    newer = tmp_path / "newer.jsonl"
    newer.write_text(json.dumps({**records[0], "version": SCHEMA_VERSION + 1}) + "\n")
    with pytest.raises(ValueError, match="schema version 2.*upgrade pastel_lite"):
        LabelingSession.resume(newer)
    broken = tmp_path / "broken.jsonl"
    broken.write_text(json.dumps(records[0]) + "\n" + json.dumps({"type": "answer", "t": 1}) + "\n")
    with pytest.raises(ValueError, match="line 2, field 'pair': missing"):
        LabelingSession.resume(broken)
    garbage = tmp_path / "garbage.jsonl"
    garbage.write_text("hello\nworld\n")
    with pytest.raises(ValueError, match="line 1 is not valid JSON"):
        read_log(garbage)
    garbage.write_text('{"a": 1}\n')
    with pytest.raises(ValueError, match="not a pastel_lite session log"):
        read_log(garbage)
    with pytest.raises(ValueError, match="no session log at"):
        read_log(tmp_path / "missing.jsonl")
    with pytest.raises(ValueError, match="already holds a session log"):
        LabelingSession(POTHOLE, session.log_path)


def test_a_log_from_other_code_or_config_is_refused(session: LabelingSession, tmp_path: Path) -> None:
    session.answer("left")
    header, record = lines(session.log_path)
    other = tmp_path / "other.jsonl"
    swapped = {**record, "pair": record["pair"][::-1], "left": record["right"], "right": record["left"]}
    other.write_text(json.dumps(header) + "\n" + json.dumps(swapped) + "\n")
    with pytest.raises(ValueError, match="does not belong to this code/config"):
        LabelingSession.resume(other)
    reseeded = {**header, "seed": header["seed"] + 1}
    other.write_text(json.dumps(reseeded) + "\n" + json.dumps(record) + "\n")
    with pytest.raises(ValueError, match="does not belong to this code/config"):
        LabelingSession.resume(other)


def test_export_writes_json_and_a_python_function(session: LabelingSession) -> None:
    session.answer("left")
    json_path, py_path = session.export()
    assert json_path.parent == py_path.parent == session.log_path.parent
    tree = session.recommendation()
    assert from_json(json_path.read_text()) == tree
    namespace: dict = {}
    exec(py_path.read_text(), namespace)
    assert callable(namespace["policy"])


KILLED = textwrap.dedent("""
    import dataclasses, sys
    from pastel_lite.envs import POTHOLE
    from pastel_lite.pastel import PastelConfig
    from pastel_lite.session import LabelingSession
    config = dataclasses.replace(PastelConfig.quick(), n_queries=50)
    session = LabelingSession(POTHOLE, sys.argv[1], seed=5, config=config)
    while True:
        session.answer(("left", "right", "same")[session.t % 3])
        print(session.t, flush=True)
""")


@pytest.mark.integration
def test_a_killed_session_resumes_with_every_complete_answer(tmp_path: Path) -> None:
    log = tmp_path / "killed.jsonl"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(log)], stdout=subprocess.PIPE, text=True)
    try:
        reported = [int(proc.stdout.readline()) for _ in range(3)]
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert reported == [1, 2, 3] and proc.returncode == -signal.SIGKILL
    resumed = LabelingSession.resume(log)  # may warn about a half-written 4th line
    assert resumed.t >= 3  # every answer the process reported is in the log
    assert resumed.t == len(lines(log)) - 1
    assert [a.choice for a in resumed.history] == [("left", "right", "same")[t % 3] for t in range(resumed.t)]


def test_the_shipped_example_log_is_a_valid_session_log() -> None:
    path = shipped("sessions", "example-PotholeWorld-v0.jsonl")
    header, records, dropped = read_log(path)
    assert (header["env_id"], header["version"], dropped) == (POTHOLE, SCHEMA_VERSION, "")
    answers = [Answer.from_record(r) for r in records]
    assert [a.t for a in answers] == list(range(1, len(answers) + 1)) and len(answers) == 5
    assert all(a.pair[0] != a.pair[1] and a.choice in ("left", "right") for a in answers)


def test_a_log_written_before_the_anchored_estimator_still_resumes(tmp_path: Path) -> None:
    """The shipped example predates `estimator`, `nonnegative`, `prior_scale` and `first`."""
    log = tmp_path / "example.jsonl"
    log.write_bytes(shipped("sessions", "example-PotholeWorld-v0.jsonl").read_bytes())
    assert "estimator" not in read_log(log)[0]["config"]
    resumed = LabelingSession.resume(log)
    assert resumed.t == 5
    assert (resumed.config.estimator, resumed.config.nonnegative, resumed.config.adaptive.first) == (
        "sgd",
        False,
        None,
    )


def test_session_log_writes_reads_and_drops_a_cut_off_line(tmp_path: Path) -> None:
    from pastel_lite import session, session_log

    assert (session.Answer, session.read_log, session.SCHEMA_VERSION) == (
        session_log.Answer,
        session_log.read_log,
        session_log.SCHEMA_VERSION,
    )
    log = tmp_path / "log.jsonl"
    header = json.loads(json.dumps(session_log.new_header(POTHOLE, 4, CONFIG)))  # tuples as lists
    answer = Answer(1, (2, 0), Leaf(0), Split(0, 0.5, Leaf(1), Leaf(0)), True, "same", 99.0)
    session_log.rewrite_log(log, [header])
    session_log.append_record(log, answer.to_record(POTHOLE))
    with open(log, "a") as fh:
        fh.write('{"type": "ans')
    read_header, records, dropped = session_log.read_log(log)
    assert (read_header, dropped) == (header, '{"type": "ans')
    assert [Answer.from_record(r) for r in records] == [answer]
    assert session_log.config_from_dict(PastelConfig, read_header["config"]) == CONFIG
    session_log.rewrite_log(log, [header])
    assert session_log.read_log(log) == (header, [], "")
    assert [p.name for p in tmp_path.iterdir()] == ["log.jsonl"]  # no temp file left behind
    with pytest.raises(ValueError, match="has no field"):
        session_log.config_from_dict(PastelConfig, {**read_header["config"], "bogus": 1})
    default = json.loads(json.dumps(session_log.new_header(POTHOLE, 4, PastelConfig())))
    assert default["config"]["evolve"] is None  # the env's default EA, logged as such
    assert session_log.config_from_dict(PastelConfig, default["config"]) == PastelConfig()
