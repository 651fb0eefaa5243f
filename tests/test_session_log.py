"""The session-log format on its own: whole appends on a failing disk, repairs, field checks, a fuzz."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings, strategies as st

from pastel_lite import session_log
from pastel_lite.envs import POTHOLE
from pastel_lite.pastel import PastelConfig
from pastel_lite.session_log import Answer, append_record, read_log, rewrite_log, scan_log
from pastel_lite.trees import Leaf, Split
from tests.disk_faults import FailingDisk

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=4)
FUZZ_EXAMPLES = int(os.environ.get("PASTEL_FUZZ_EXAMPLES", "300"))
"""Examples of the read_log fuzz; the default keeps `make test` quick (run it once with 10000)."""


def header() -> dict:
    return json.loads(json.dumps(session_log.new_header(POTHOLE, 4, CONFIG)))


def answer_record(t: int, choice: str = "left", left_is_a: bool = True) -> dict:
    answer = Answer(t, (t, t + 10), Split(0, 40.5 + t, Leaf(0), Leaf(2)), Leaf(1), left_is_a, choice, 1e9 + t)
    return answer.to_record(POTHOLE)


def write_log(path: Path, n_answers: int) -> list[bytes]:
    """A log with `n_answers` answers; returns its lines, each with its newline."""
    records = [header()] + [answer_record(t) for t in range(1, n_answers + 1)]
    lines = [(json.dumps(r) + "\n").encode() for r in records]
    path.write_bytes(b"".join(lines))
    return lines


@pytest.mark.parametrize("room", [0, 1, 37, 300])
def test_a_failed_append_leaves_the_file_as_it_was(tmp_path: Path, monkeypatch, room: int) -> None:
    log = tmp_path / "log.jsonl"
    write_log(log, 2)
    before = log.read_bytes()
    monkeypatch.setattr(os, "write", FailingDisk(room))
    with pytest.raises(OSError, match="the answer was NOT saved.*the log is unchanged") as info:
        append_record(log, answer_record(3))
    monkeypatch.undo()
    assert info.value.errno == errno.ENOSPC
    assert log.read_bytes() == before
    append_record(log, answer_record(3))
    assert [r["t"] for r in read_log(log)[1]] == [1, 2, 3]


def test_a_failed_fsync_is_cut_back_too(tmp_path: Path, monkeypatch) -> None:
    log = tmp_path / "log.jsonl"
    write_log(log, 1)
    before = log.read_bytes()

    def fsync(fd: int) -> None:
        raise OSError(errno.EIO, "Input/output error")

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError, match="NOT saved.*Input/output error"):
        append_record(log, answer_record(2))
    monkeypatch.undo()
    assert log.read_bytes() == before


def test_a_complete_last_line_without_newline_is_kept_and_repaired(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 2)
    log.write_bytes(b"".join(lines)[:-1])  # an editor stripped the final newline
    head, records, dropped = read_log(log)
    assert [r["t"] for r in records] == [1, 2] and dropped == ""
    append_record(log, answer_record(3))
    assert log.read_bytes() == b"".join(lines) + (json.dumps(answer_record(3)) + "\n").encode()


def test_blank_lines_are_ignored(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 2)
    log.write_bytes(lines[0] + b"\n" + lines[1] + b"  \n" + lines[2] + b"\n\n")
    assert [r["t"] for r in read_log(log)[1]] == [1, 2]
    append_record(log, answer_record(3))
    assert [r["t"] for r in read_log(log)[1]] == [1, 2, 3]


def test_append_after_a_cut_off_line_refuses_and_changes_nothing(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 1)
    log.write_bytes(b"".join(lines) + b'{"type": "answer", "t": 2, "pa')
    before = log.read_bytes()
    with pytest.raises(ValueError, match="ends in a cut-off line, so nothing was appended"):
        append_record(log, answer_record(2))
    assert log.read_bytes() == before
    head, records, dropped = read_log(log)
    assert len(records) == 1 and dropped == '{"type": "answer", "t": 2, "pa'


def test_rewrite_uses_one_fixed_temp_name_and_leaves_none(tmp_path: Path) -> None:
    log = tmp_path / "log.jsonl"
    (tmp_path / "log.jsonl.tmp").write_text("left by an interrupted undo")
    rewrite_log(log, [header()])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.jsonl"]


HEADER_EDITS = [
    (lambda h: h.pop("seed"), "line 1, field 'seed': expected an integer"),
    (lambda h: h.update(seed=-1), "line 1, field 'seed'.*got -1"),
    (lambda h: h.update(seed="4"), "line 1, field 'seed'.*got '4'"),
    (lambda h: h.update(seed=2**63), "line 1, field 'seed'"),
    (lambda h: h.update(version="1"), "line 1, field 'version': expected a positive integer"),
    (lambda h: h.update(version=0), "line 1, field 'version'"),
    (lambda h: h.update(env_id="MountainCar-v0"), "line 1, field 'env_id': expected one of"),
    (lambda h: h.pop("config"), "line 1, field 'config': expected an object"),
    (lambda h: h.update(config=[1, 2]), "line 1, field 'config'"),
    (lambda h: h.update(created=5), "line 1, field 'created': expected a string"),
    (lambda h: h.update(schema="other"), "is not a pastel_lite session log"),
]


@pytest.mark.parametrize("edit, message", HEADER_EDITS)
def test_a_hand_edited_header_is_refused_naming_the_field(tmp_path: Path, edit, message: str) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 1)
    h = json.loads(lines[0])
    edit(h)
    log.write_bytes((json.dumps(h) + "\n").encode() + lines[1])
    with pytest.raises(ValueError, match=message):
        read_log(log)
    with pytest.raises(ValueError, match=message):
        read_log(log, upto="last_good")  # nothing can be resumed without a header


ANSWER_EDITS = [
    (lambda r: r.update(type="note"), "field 'type': expected 'answer'"),
    (lambda r: r.pop("o"), "field 'o': missing"),
    (lambda r: r.update(t=5), "field 't': expected 2"),
    (lambda r: r.update(t="2"), "field 't': expected 2"),
    (lambda r: r.update(pair=[3, 3]), "field 'pair': expected two different"),
    (lambda r: r.update(pair=[1, 2, 3]), "field 'pair'"),
    (lambda r: r.update(pair=[1, True]), "field 'pair'"),
    (lambda r: r.update(left={"tree": {"action": 0}}), "field 'left': expected a PotholeWorld-v0 tree"),
    (lambda r: r["right"]["tree"].update(action=9), "field 'right':.*out of range"),
    (lambda r: r.update(left_is="c"), "field 'left_is': expected 'a' or 'b'"),
    (lambda r: r.update(choice="both"), "field 'choice': expected one of"),
    (lambda r: r.update(o=0.0), "field 'o': expected 1.0 .*choice 'left' with left_is 'a'"),
    (lambda r: r.update(left_is="b"), "field 'o': expected 0.0"),
    (lambda r: r.update(time="noon"), "field 'time': expected a finite number"),
    (lambda r: r.update(time=None), "field 'time'"),
]


@pytest.mark.parametrize("edit, message", ANSWER_EDITS)
def test_a_hand_edited_answer_is_refused_naming_line_and_field(tmp_path: Path, edit, message: str) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 3)
    record = json.loads(lines[2])
    edit(record)
    edited = (json.dumps(record) + "\n").encode()
    log.write_bytes(lines[0] + lines[1] + edited + lines[3])
    with pytest.raises(ValueError, match=f"line 3, {message}.*upto='last_good'.*resumes the 1 answer"):
        read_log(log)
    head, records, dropped = read_log(log, upto="last_good")
    assert [r["t"] for r in records] == [1]
    assert dropped.encode() == edited + lines[3]  # verbatim, from the damaged line on
    assert log.read_bytes() == lines[0] + lines[1] + edited + lines[3]  # reading changes nothing


@pytest.mark.parametrize(
    "line, message",
    [
        (b'{"type": "answer", "t": 2, "t": 2}', "duplicate key 't'"),
        (b"[" * 5000 + b"]" * 5000, "nested more than 100 levels"),
        (b'{"a": ' + b"[" * 150 + b"]" * 150 + b"}", "nested more than 100 levels"),
        (b'{"time": ' + b"9" * 401 + b"}", "an integer with 401 digits"),
        (b'{"time": 1e999}', "out of range"),
        (b'{"time": NaN}', "NaN is not a number JSON allows"),
        (b'{"time": \xff}', "not UTF-8"),
        (b"{'t': 2}", "not valid JSON"),
    ],
)
def test_json_traps_give_a_located_value_error(tmp_path: Path, line: bytes, message: str) -> None:
    log = tmp_path / "log.jsonl"
    lines = write_log(log, 1)
    log.write_bytes(b"".join(lines) + line + b"\n" + lines[1])
    with pytest.raises(ValueError, match=f"line 3 .*{message}|line 3, .*{message}"):
        read_log(log)


def test_config_errors_name_the_field() -> None:
    config = header()["config"]
    evolve = config["evolve"]
    with pytest.raises(ValueError, match=r"field 'config.n_estimates': expected an integer, got '8'"):
        session_log.config_from_dict(PastelConfig, {**config, "n_estimates": "8"})
    with pytest.raises(ValueError, match=r"field 'config.evolve.population': expected an integer"):
        session_log.config_from_dict(PastelConfig, {**config, "evolve": {**evolve, "population": 2.5}})
    with pytest.raises(ValueError, match=r"field 'config.evolve.mutation_weights': expected a list of 3"):
        session_log.config_from_dict(PastelConfig, {**config, "evolve": {**evolve, "mutation_weights": [1]}})
    with pytest.raises(ValueError, match=r"field 'config.adaptive': expected an object of AdaptiveConfig"):
        session_log.config_from_dict(PastelConfig, {**config, "adaptive": 3})
    with pytest.raises(ValueError, match=r"field 'config': .*particles must be at least 1"):
        session_log.config_from_dict(PastelConfig, {**config, "particles": 0})
    with pytest.raises(ValueError, match=r"field 'config.use_ea': expected true or false"):
        session_log.config_from_dict(PastelConfig, {**config, "use_ea": 1})
    assert session_log.config_from_dict(PastelConfig, config) == CONFIG


def test_check_seed() -> None:
    assert session_log.check_seed(0) == 0 and session_log.check_seed(2**63 - 1) == 2**63 - 1
    for bad in (-1, 2.5, 2**63, "3", True, None):
        with pytest.raises(ValueError, match="seed must be an integer from 0 to 2\\*\\*63 - 1"):
            session_log.check_seed(bad)


# --- fuzz ---------------------------------------------------------------------------------------

_VALID = b"".join((json.dumps(r) + "\n").encode() for r in [header()] + [answer_record(t) for t in (1, 2, 3)])
_SCALARS = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8)
_JSON = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)
_FIELDS = [
    "schema",
    "version",
    "env_id",
    "seed",
    "config",
    "type",
    "t",
    "pair",
    "left",
    "right",
    "left_is",
    "choice",
    "o",
    "time",
    "tree",
    "action",
    "feature",
    "threshold",
]


def _set_field(data: bytes, line: int, path: list[str], value: object) -> bytes:
    """`data` with the value at key path `path` of line `line` replaced (or added) by `value`."""
    lines = data.split(b"\n")
    line %= len(lines) - 1
    node = record = json.loads(lines[line])
    for key in path[:-1]:
        node = node.get(key) if isinstance(node, dict) and isinstance(node.get(key), dict) else node
    if isinstance(node, dict):
        node[path[-1]] = value
    lines[line] = json.dumps(record).encode()
    return b"\n".join(lines)


_MUTATIONS = st.one_of(
    st.binary(max_size=300),  # anything at all
    st.builds(lambda cut: _VALID[:cut], st.integers(0, len(_VALID))),  # cut off anywhere
    st.builds(
        lambda at, junk: _VALID[:at] + junk + _VALID[at:],
        st.integers(0, len(_VALID)),
        st.binary(min_size=1, max_size=8),
    ),  # bytes inserted
    st.builds(lambda at, n: _VALID[:at] + _VALID[at + n :], st.integers(0, len(_VALID)), st.integers(1, 40)),
    st.builds(
        _set_field,
        st.just(_VALID),
        st.integers(0, 3),
        st.lists(st.sampled_from(_FIELDS), min_size=1, max_size=3),
        _JSON,
    ),  # a field's value replaced
)


@settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=_MUTATIONS, upto=st.sampled_from([None, "last_good"]))
def test_fuzz_read_log_raises_only_value_errors(data: bytes, upto: str | None) -> None:
    """Any bytes: `read_log` returns a checked log or raises `ValueError` (set PASTEL_FUZZ_EXAMPLES)."""
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "fuzz.jsonl"
        log.write_bytes(data)
        try:
            head, records, dropped = read_log(log, upto=upto)
        except ValueError:
            event("refused with ValueError")
            return
        event("read")
        assert head["schema"] == session_log.SCHEMA
        assert [r["t"] for r in records] == list(range(1, len(records) + 1))
        for record in records:
            Answer.from_record(record)
        scan = scan_log(log, upto=upto)
        assert scan.data[: scan.cut] + scan.dropped == data  # nothing read is lost
