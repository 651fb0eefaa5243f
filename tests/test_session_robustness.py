"""LabelingSession under failures: a full disk, two writers, two threads, hand edits, bad arguments."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.pastel import PastelConfig
from pastel_lite.session import LabelingSession, read_log
from tests.disk_faults import FailingDisk

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=6)
ROOT = Path(__file__).parents[1]


def new(path: Path, answers: tuple[str, ...] = (), **kwargs) -> LabelingSession:
    session = LabelingSession(POTHOLE, path, seed=2, config=kwargs.pop("config", CONFIG), **kwargs)
    for choice in answers:
        session.answer(choice)
    return session


def choices(path: Path) -> list[str]:
    return [r["choice"] for r in read_log(path)[1]]


def assert_same_session(a: LabelingSession, b: LabelingSession) -> None:
    assert (a.t, a.pair_index, a.history) == (b.t, b.pair_index, b.history)
    assert np.array_equal(a.state.estimates, b.state.estimates)


# --- a full disk ----------------------------------------------------------------------------------


def test_a_full_disk_loses_no_answer_and_keeps_the_pair(tmp_path: Path, monkeypatch) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right"))
    pair, before = session.pair_index, session.log_path.read_bytes()
    monkeypatch.setattr(os, "write", FailingDisk(100))
    with pytest.raises(OSError, match="the answer was NOT saved.*No space left.*answer again"):
        session.answer("same")
    with pytest.raises(OSError, match="NOT saved"):
        session.answer("same")  # still full: refused again, not appended onto a fragment
    monkeypatch.undo()
    assert (session.t, session.pair_index) == (2, pair) and session.log_path.read_bytes() == before
    session.answer("same")  # space again: the same pair is answered and saved
    assert choices(session.log_path) == ["left", "right", "same"]
    assert_same_session(LabelingSession.resume(session.log_path), session)


def test_a_full_disk_during_undo_and_export_changes_nothing(tmp_path: Path, monkeypatch) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right"))
    json_path, py_path = session.export()
    exported, before = json_path.read_bytes(), session.log_path.read_bytes()
    session.answer("left")
    logged = session.log_path.read_bytes()
    monkeypatch.setattr(os, "write", FailingDisk(10))
    with pytest.raises(OSError, match="the undo was NOT done.*still holds answer 3"):
        session.undo()
    with pytest.raises(OSError):
        session.export()
    monkeypatch.undo()
    assert session.t == 3 and session.log_path.read_bytes() == logged
    assert json_path.read_bytes() == exported and py_path.stat().st_size > 0
    assert not list(tmp_path.glob("*.tmp"))
    session.undo()
    assert session.log_path.read_bytes() == before


def _mount_tmpfs(folder: Path, size: str) -> bool:
    if not sys.platform.startswith("linux") or shutil.which("mount") is None:
        return False
    folder.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True
    )
    return done.returncode == 0


def test_a_real_full_tmpfs(tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "64k"):
        pytest.skip("mounting a tmpfs is not permitted here (the injected full-disk tests above still ran)")
    session = None
    try:
        session = new(disk / "s.jsonl", config=dataclasses.replace(CONFIG, n_queries=200))
        filler = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
        try:  # fill every free page but the log's last one
            while os.write(filler, b"x" * 1024):
                pass
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
        finally:
            os.close(filler)
        acknowledged, error = 0, None
        for _ in range(50):
            try:
                session.answer("left")
                acknowledged += 1
            except OSError as exc:
                error = exc
                break
        assert error is not None and error.errno == errno.ENOSPC and "NOT saved" in str(error)
        assert session.t == acknowledged and len(read_log(session.log_path)[1]) == acknowledged
        assert session.log_path.read_bytes().endswith(b"\n")
        (disk / "filler").unlink()
        session.answer("right")
        session.close()
        resumed = LabelingSession.resume(session.log_path)
        assert resumed.t == acknowledged + 1
        resumed.close()
    finally:
        if session is not None:
            session.close()
        subprocess.run(["umount", "-l", str(disk)], check=True)


# --- two writers ----------------------------------------------------------------------------------


def test_a_newer_session_in_this_process_takes_the_log_over(tmp_path: Path) -> None:
    old = new(tmp_path / "s.jsonl", ("left", "right"))
    newer = LabelingSession.resume(old.log_path)
    assert old.closed and not newer.closed and "closed" in repr(old)
    for act in (lambda: old.answer("left"), old.undo):
        with pytest.raises(ValueError, match="superseded by a newer session.*re-run from the newest widget"):
            act()
    assert old.recommendation() == newer.recommendation()  # reading the old object still works
    newer.answer("same")
    newer.undo()
    newer.answer("left")
    assert [r["t"] for r in read_log(old.log_path)[1]] == [1, 2, 3]
    newest = LabelingSession.resume(old.log_path)
    assert newer.closed and newest.t == 3


def test_closing_releases_the_log(tmp_path: Path) -> None:
    with new(tmp_path / "s.jsonl", ("left",)) as session:
        assert (tmp_path / "s.jsonl.lock").is_file()
    assert session.closed and not (tmp_path / "s.jsonl.lock").exists()
    with pytest.raises(ValueError, match="this session is closed; LabelingSession.resume"):
        session.answer("left")
    session.close()  # again: nothing to do
    assert LabelingSession.resume(session.log_path).t == 1


def test_a_dropped_session_releases_the_log(tmp_path: Path) -> None:
    path = tmp_path / "s.jsonl"
    session = new(path, ("left",))
    del session  # garbage: its finalizer releases the lock
    assert not (tmp_path / "s.jsonl.lock").exists()


HOLD = textwrap.dedent("""
    import sys, time
    from pastel_lite.session import LabelingSession
    session = LabelingSession.resume(sys.argv[1])
    print("holding", flush=True)
    time.sleep(60)
""")

TRY = textwrap.dedent("""
    import sys
    from pastel_lite.session import LabelingSession
    try:
        LabelingSession.resume(sys.argv[1])
    except ValueError as exc:
        print(exc)
        sys.exit(3)
""")


@pytest.mark.integration
def test_another_process_is_told_who_holds_the_log(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left",))
    done = subprocess.run(
        [sys.executable, "-c", TRY, str(session.log_path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 3, done.stderr
    assert f"in use by another labelling session (pid {os.getpid()} on host" in done.stdout
    session.close()
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(session.log_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        with pytest.raises(ValueError, match=f"in use by another labelling session \\(pid {holder.pid} "):
            LabelingSession.resume(session.log_path)
    finally:
        holder.kill()
        holder.wait()
    assert LabelingSession.resume(session.log_path).t == 1  # the OS dropped the dead holder's lock


def test_two_threads_on_one_session_never_double_an_answer(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl")
    outcomes: list[str] = []
    start = threading.Barrier(2)

    def click(choice: str) -> None:  # two views both showing query 1
        start.wait()
        try:
            session.answer(choice, query=1)
            outcomes.append("saved")
        except ValueError as exc:
            outcomes.append(str(exc))

    threads = [threading.Thread(target=click, args=(c,)) for c in ("left", "right")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    refused = [o for o in outcomes if o != "saved"]
    assert len(outcomes) == 2 and session.t == 1 and len(refused) == 1
    assert refused[0].startswith("this view shows query 1 but the session is at query 2")
    assert len(read_log(session.log_path)[1]) == 1

    def answer_three() -> None:
        for _ in range(2):
            session.answer("same")

    threads = [threading.Thread(target=answer_three) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert [r["t"] for r in read_log(session.log_path)[1]] == [1, 2, 3, 4, 5]
    assert_same_session(LabelingSession.resume(session.log_path), session)


def test_the_query_number_is_checked(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left",))
    with pytest.raises(ValueError, match="this view shows query 1 but the session is at query 2"):
        session.answer("right", query=1)
    with pytest.raises(ValueError, match="query must be the 1-based query number"):
        session.answer("right", query="2")
    session.answer("right", query=2)
    assert choices(session.log_path) == ["left", "right"]


def test_a_log_changed_behind_the_sessions_back_is_not_written(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right"))
    edited = session.log_path.read_text().replace('"choice": "right"', '"choice": "same" ')  # same size
    session.log_path.write_text(edited)
    for act in (lambda: session.answer("left"), session.undo):
        with pytest.raises(ValueError, match="changed outside this session.*Nothing was written"):
            act()
    assert session.t == 2 and session.log_path.read_text() == edited


# --- hand edits -----------------------------------------------------------------------------------


def test_a_newline_less_last_answer_and_blank_lines_are_kept(tmp_path: Path, recwarn) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right"))
    session.close()
    raw = session.log_path.read_bytes()
    session.log_path.write_bytes(raw[:-1])
    resumed = LabelingSession.resume(session.log_path)
    assert resumed.t == 2 and resumed.dropped == "" and session.log_path.read_bytes() == raw[:-1]
    resumed.answer("same")
    assert choices(session.log_path) == ["left", "right", "same"]
    resumed.close()
    session.log_path.write_bytes(session.log_path.read_bytes() + b"\n\n")
    again = LabelingSession.resume(session.log_path)
    assert again.t == 3
    again.undo()
    assert choices(session.log_path) == ["left", "right"]
    assert not recwarn.list and not (tmp_path / "s.jsonl.damaged").exists()


def test_damage_in_the_middle_resumes_up_to_the_last_good_answer(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right", "same", "left"))
    session.close()
    lines = session.log_path.read_bytes().splitlines(keepends=True)
    edited = lines[3].replace(b'"choice": "same"', b'"choice": "both"')
    session.log_path.write_bytes(b"".join(lines[:3] + [edited] + lines[4:]))
    with pytest.raises(ValueError, match=r"line 4, field 'choice'.*upto='last_good'\) resumes the 2 answer"):
        LabelingSession.resume(session.log_path)
    with pytest.warns(UserWarning, match="line 4, field 'choice'.*the 2 answer.*verbatim"):
        resumed = LabelingSession.resume(session.log_path, upto="last_good")
    assert resumed.t == 2 and resumed.history == session.history[:2]
    assert session.log_path.read_bytes() == b"".join(lines[:3])
    damaged = tmp_path / "s.jsonl.damaged"
    assert damaged.read_bytes() == edited + lines[4] and resumed.dropped == damaged.read_text()
    resumed.answer("left")
    assert choices(session.log_path) == ["left", "right", "left"]


def test_an_answer_the_replay_does_not_ask_is_damage_too(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left", "right", "same"))
    session.close()
    lines = session.log_path.read_bytes().splitlines(keepends=True)
    record = json.loads(lines[2])
    record.update(pair=record["pair"][::-1], left=record["right"], right=record["left"])
    swapped = (json.dumps(record) + "\n").encode()
    session.log_path.write_bytes(lines[0] + lines[1] + swapped + lines[3])
    with pytest.raises(ValueError, match="line 3, answer 2 was about.*the line was edited, or.*upto='last"):
        LabelingSession.resume(session.log_path)
    with pytest.warns(UserWarning, match="line 3, answer 2"):
        resumed = LabelingSession.resume(session.log_path, upto="last_good")
    assert resumed.t == 1 and (tmp_path / "s.jsonl.damaged").read_bytes() == swapped + lines[3]


def test_a_cut_off_line_goes_to_the_damaged_file(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left",))
    session.close()
    with open(session.log_path, "ab") as fh:
        fh.write(b'{"type": "answer", "t": 2, "pa')
    with pytest.warns(UserWarning, match="line 3 is cut off"):
        resumed = LabelingSession.resume(session.log_path)
    assert (tmp_path / "s.jsonl.damaged").read_bytes() == b'{"type": "answer", "t": 2, "pa'
    assert resumed.t == 1 and session.log_path.read_bytes().endswith(b"\n")


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda h: h.pop("seed"), "line 1, field 'seed'"),
        (lambda h: h.pop("config"), "line 1, field 'config'"),
        (
            lambda h: h["config"].update(n_estimates="8"),
            "line 1, field 'config.n_estimates': expected an int",
        ),
        (lambda h: h["config"]["evolve"].update(population=None), "line 1, field 'config.evolve.population'"),
        (lambda h: h["config"].update(bogus=1), "line 1, field 'config': PastelConfig has no field"),
        (lambda h: h.update(version=2), "schema version 2.*upgrade"),
    ],
)
def test_a_hand_edited_header_is_refused_naming_the_field(tmp_path: Path, edit, message: str) -> None:
    session = new(tmp_path / "s.jsonl", ("left",))
    session.close()
    head, *rest = session.log_path.read_bytes().splitlines(keepends=True)
    header = json.loads(head)
    edit(header)
    session.log_path.write_bytes((json.dumps(header) + "\n").encode() + b"".join(rest))
    for upto in (None, "last_good"):
        with pytest.raises(ValueError, match=message):
            LabelingSession.resume(session.log_path, upto=upto)
    assert not (tmp_path / "s.jsonl.lock").exists()  # a failed resume does not keep the log locked


def test_stray_temp_files_of_an_interrupted_undo_are_removed(tmp_path: Path) -> None:
    session = new(tmp_path / "s.jsonl", ("left",))
    session.close()
    for name in ("s.jsonl.tmp", "s.jsonlx1_z9abc.tmp", "other.jsonl.tmp"):
        (tmp_path / name).write_text("half an undo")
    LabelingSession.resume(session.log_path)
    assert sorted(p.name for p in tmp_path.glob("*.tmp")) == ["other.jsonl.tmp"]


# --- bad arguments --------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [-1, 2.5, 2**63, "3", True, None])
def test_a_bad_seed_is_refused_before_any_file_is_written(tmp_path: Path, seed) -> None:
    with pytest.raises(ValueError, match="seed must be an integer from 0 to 2\\*\\*63 - 1"):
        LabelingSession(POTHOLE, tmp_path / "s.jsonl", seed=seed, config=CONFIG)
    assert list(tmp_path.iterdir()) == []


def test_a_folder_or_empty_log_path_is_named_as_such(tmp_path: Path) -> None:
    for make in (lambda p: LabelingSession(POTHOLE, p, config=CONFIG), LabelingSession.resume):
        with pytest.raises(ValueError, match="log_path is empty"):
            make("")
        with pytest.raises(ValueError, match=f"{tmp_path} is a directory; pass a file path inside it"):
            make(tmp_path)
    with pytest.raises(ValueError, match="upto must be one of"):
        LabelingSession.resume(tmp_path / "s.jsonl", upto="all")
    with pytest.raises(ValueError, match="config must be a PastelConfig"):
        LabelingSession(POTHOLE, tmp_path / "s.jsonl", config={"n_queries": 3})
    assert list(tmp_path.iterdir()) == []


# --- the newest unfinished log --------------------------------------------------------------------


def test_latest_picks_the_newest_unfinished_log_of_the_env(tmp_path: Path) -> None:
    assert LabelingSession.latest(POTHOLE, tmp_path / "missing") is None
    assert LabelingSession.latest(POTHOLE, tmp_path) is None
    short = dataclasses.replace(CONFIG, n_queries=2)

    def log(name: str, env_id: str, created: str, answers: int) -> Path:
        session = LabelingSession(env_id, tmp_path / name, seed=1, config=short)
        for _ in range(answers):
            session.answer("left")
        session.close()
        header, *rest = session.log_path.read_bytes().splitlines(keepends=True)
        edited = {**json.loads(header), "created": created}
        session.log_path.write_bytes((json.dumps(edited) + "\n").encode() + b"".join(rest))
        return session.log_path

    older = log("older.jsonl", POTHOLE, "2026-01-01T10:00:00+0000", 1)
    newer = log("newer.jsonl", POTHOLE, "2026-01-01T12:00:00+0200", 0)  # 10:00 UTC, written later
    log("finished.jsonl", POTHOLE, "2026-03-01T10:00:00+0000", 2)
    cartpole = log("cartpole.jsonl", CARTPOLE, "2026-03-01T10:00:00+0000", 1)
    (tmp_path / "corrupt.jsonl").write_text("not a log\n")
    (tmp_path / "notes.txt").write_text("not even a .jsonl")
    os.utime(older, (time.time() - 100, time.time() - 100))
    with pytest.warns(UserWarning, match="skipped .*corrupt.jsonl: .*line 1 is not valid JSON"):
        assert LabelingSession.latest(POTHOLE, tmp_path) == newer  # same created time: newer mtime wins
    os.utime(older, None)
    os.utime(newer, (time.time() - 100, time.time() - 100))
    with pytest.warns(UserWarning, match="corrupt.jsonl"):
        assert LabelingSession.latest(POTHOLE, tmp_path) == older
    with pytest.warns(UserWarning, match="corrupt.jsonl"):
        assert LabelingSession.latest(CARTPOLE, tmp_path) == cartpole
    with pytest.raises(ValueError, match="unknown env id"):
        LabelingSession.latest("Pong-v5", tmp_path)


def test_the_shipped_example_and_its_copy_resume_identically(tmp_path: Path) -> None:
    shipped = ROOT / "pastel_lite" / "data" / "sessions" / "example-PotholeWorld-v0.jsonl"
    copy = tmp_path / "example.jsonl"
    copy.write_bytes(shipped.read_bytes())
    resumed = LabelingSession.resume(copy)
    assert resumed.t == 5 and copy.read_bytes() == shipped.read_bytes()  # resuming rewrites nothing
    resumed.answer("left")
    resumed.undo()
    assert copy.read_bytes() == shipped.read_bytes()  # undo keeps the person's own bytes
