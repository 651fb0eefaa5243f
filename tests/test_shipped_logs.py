"""The shipped session logs replay exactly: every logged pair, its placement and the recommendations.

The logs hold the pairs shown and the answers, not the recommendations; `RECOMMENDED` holds those
of each query, recorded from the loop at commit e05e50d (before it was split into modules), so a
refactor that changes a recommendation without changing a pair is caught too. Student 30's, the
class's CartPole session, were recorded again when CartPole runs began to start with the library
(candidates 60-87 are the library's, 88 on the EAs' children).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pastel_lite.data_files import shipped
from pastel_lite.pastel import PastelConfig, init_state, propose, step
from pastel_lite.session import LabelingSession
from pastel_lite.session_log import Answer, config_from_dict, read_log
from pastel_lite.session_view import left_is_a

RECOMMENDED = {  # log -> candidate index recommended after each answer
    ("sessions", "example-PotholeWorld-v0.jsonl"): [0, 0, 0, 49, 49],  # the paper's Eq. 7, 8 and vote
    ("classes", "example", "simulated-student-08.jsonl"): [0, 0, 48, 48, 0, 0, 0, 0, 0, 0, 0, 0],
    ("classes", "example", "simulated-student-30.jsonl"): [79, 92, 79, 73, 74, 72, 73, 73, 73, 100, 100, 100],
}


@pytest.mark.parametrize("parts", list(RECOMMENDED), ids=lambda parts: parts[-1])
def test_a_shipped_log_replays_through_the_bare_loop_exactly(parts):
    header, records, dropped = read_log(shipped(*parts))
    assert dropped == ""
    state = init_state(
        header["env_id"], config_from_dict(PastelConfig, header["config"]), seed=header["seed"]
    )
    for t, record in enumerate(records):
        answer = Answer.from_record(record)
        a, b = pair = propose(state)
        shown = (state.candidates[a], state.candidates[b])[:: 1 if answer.left_is_a else -1]
        assert (answer.t, answer.pair, answer.left_is_a) == (t + 1, pair, left_is_a(header["seed"], t))
        assert (answer.left, answer.right) == shown
        state = step(state, pair, answer.o)
    assert [r.recommendation for r in state.history] == RECOMMENDED[parts]
    assert [r.pair for r in state.history] == [tuple(r["pair"]) for r in records]


def test_the_shipped_example_session_resumes_to_the_same_run(tmp_path: Path):
    parts = ("sessions", "example-PotholeWorld-v0.jsonl")
    log = tmp_path / "example.jsonl"
    shutil.copyfile(shipped(*parts), log)
    with LabelingSession.resume(log) as session:
        assert [r.recommendation for r in session.state.history] == RECOMMENDED[parts]
        assert [a.pair for a in session.history] == [r.pair for r in session.state.history]
    assert log.read_bytes() == shipped(*parts).read_bytes()  # resuming changed nothing on disk
