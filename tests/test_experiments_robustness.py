"""The experiments never lose a result: whole rows, repaired torn files, one run per folder,
duplicate-free summaries, atomic and self-healing caches, and a command line that refuses nonsense.

The sweep killed at random moments is `scripts/sweep_kill_harness.py` (minutes, not a unit test).
"""

from __future__ import annotations

import csv
import errno
import fcntl
import io
import json
import os
import re
import warnings

import numpy as np
import pytest

from pastel_lite import atomic_files, experiments as ex, json_cache, reference_caches, report, runs_file
from pastel_lite.envs import POTHOLE
from pastel_lite.tree_formats import to_json
from pastel_lite.trees import Leaf

HEADER = (",".join(ex.COLUMNS) + "\r\n").encode()


def _row(theta_index: int = 0, seed: int = 0, score: float = 0.5, method: str = "PASTEL") -> dict:
    row = {c: "0" for c in ex.COLUMNS}
    row.update(
        env=POTHOLE,
        method=method,
        regime="beta10",
        theta_index=str(theta_index),
        seed=str(seed),
        score=str(score),
        curve=json.dumps([score]),
        cosine="[]",
        tree='{"a": "b, c"}',
    )
    return row


def _line(row: dict) -> bytes:
    text = io.StringIO()
    csv.DictWriter(text, fieldnames=ex.COLUMNS).writerow(row)
    return text.getvalue().encode()


# --- the results file ------------------------------------------------------------------------


def test_a_new_results_file_gets_its_header_before_any_row(tmp_path):
    path = tmp_path / "runs.csv"
    assert ex.repair_results(path) == [] and path.read_bytes() == HEADER
    path.write_bytes(b"")  # killed before the old code flushed its header: an empty file
    assert ex.repair_results(path) == [] and path.read_bytes() == HEADER
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    ex.append_row(fd, _row())
    os.close(fd)
    assert path.read_bytes() == HEADER + _line(_row()) and ex.read_rows(path) == [_row()]


def test_a_torn_last_row_is_skipped_on_read_and_moved_to_damaged_on_repair(tmp_path):
    path = tmp_path / "runs.csv"
    good = HEADER + _line(_row(0)) + _line(_row(1))
    torn = _line(_row(2))[:57]
    path.write_bytes(good + torn)
    with pytest.warns(UserWarning, match=r"skipped 1 torn or malformed line\(s\) \(line 4\)"):
        assert ex.read_rows(path) == [_row(0), _row(1)]
    assert path.read_bytes() == good + torn  # reading never changes the file
    with pytest.warns(UserWarning, match=r"moved 1 torn or malformed line\(s\) \(line 4\) to .*\.damaged"):
        assert ex.repair_results(path) == [_row(0), _row(1)]
    assert path.read_bytes() == good and (tmp_path / "runs.csv.damaged").read_bytes() == torn + b"\n"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a repaired file reads without a warning
        assert ex.repair_results(path) == [_row(0), _row(1)]


def test_repair_moves_headers_in_the_middle_and_rows_with_the_wrong_field_count(tmp_path):
    path = tmp_path / "runs.csv"
    glued = _line(_row(1))[:40] + _line(_row(2))  # the old writer appended onto a fragment
    path.write_bytes(HEADER + _line(_row(0)) + HEADER + glued + b"\xff\xfe\r\n" + _line(_row(3)))
    with pytest.warns(UserWarning, match=r"moved 3 torn or malformed line\(s\) \(line 3, 4, 5\)"):
        rows = ex.repair_results(path)
    assert [r["theta_index"] for r in rows] == ["0", "3"] and ex.read_rows(path) == rows
    assert (tmp_path / "runs.csv.damaged").read_bytes() == HEADER + glued + b"\xff\xfe\r\n"
    path.write_bytes(b"env,method,score\r\nx,y,1\r\n")
    with pytest.raises(ValueError, match="has the columns .* written by another version; move it away"):
        ex.repair_results(path)


def test_a_failed_row_write_is_cut_back_and_says_the_row_was_not_saved(tmp_path, monkeypatch):
    path = tmp_path / "runs.csv"
    ex.repair_results(path)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    ex.append_row(fd, _row(0))
    before = path.read_bytes()
    real_write = os.write

    def full_disk(fd: int, data) -> int:  # writes part of the row, then the disk is full
        real_write(fd, bytes(data[:25]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(runs_file.os, "write", full_disk)
    with pytest.raises(OSError, match="the row of PASTEL on PotholeWorld-v0 was not saved .No space left"):
        ex.append_row(fd, _row(1))
    monkeypatch.undo()
    assert path.read_bytes() == before
    ex.append_row(fd, _row(2))
    os.close(fd)
    assert [r["theta_index"] for r in ex.read_rows(path)] == ["0", "2"]


def test_one_run_per_results_folder(tmp_path, capsys):
    out = tmp_path / "res"
    with ex.results_lock(out) as lock_file:
        assert f"pid {os.getpid()} on " in lock_file.read_text()
        with ex.results_lock(out):  # the same process again (main around run_all): re-entrant
            pass
    fd = os.open(out / ex.LOCK_NAME, os.O_RDWR)  # another holder: a lock taken on another open file
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.ftruncate(fd, 0)
    os.write(fd, b"pid 4242 on elsewhere, started 2026-01-01 10:00:00: experiments.py all")
    try:
        with pytest.raises(ex.ResultsLocked, match=r"in use by another run \(pid 4242 on elsewhere, .*"):
            with ex.results_lock(out):
                pass
        with pytest.raises(SystemExit) as stop:
            ex.main(["table3", "--quick", "--out", str(out), "--references", str(tmp_path / "r")])
        assert stop.value.code == 1 and "pid 4242 on elsewhere" in capsys.readouterr().err
        assert not (out / "runs.csv").exists()  # nothing was touched
    finally:
        os.close(fd)
    with ex.results_lock(out):  # released with its holder
        pass


# --- summaries count each run once -----------------------------------------------------------


def test_summaries_count_each_run_once():
    rows = [_row(0, 0, 0.9), _row(0, 1, 0.7), _row(0, 2, 0.8)]
    header = {c: c for c in ex.COLUMNS}  # what a header in the middle reads as
    doubled = rows + [header] + [dict(r) for r in rows]
    with pytest.warns(UserWarning, match=r"dropped 3 repeated run\(s\) and 1 repeated header\(s\)"):
        stats = report.summarize(doubled)[(POTHOLE, "PASTEL", "beta10")]
    plain = report.summarize(rows)[(POTHOLE, "PASTEL", "beta10")]
    assert stats["n"] == plain["n"] == 3 and np.isclose(stats["se"], plain["se"])
    assert np.isclose(plain["se"], np.std([0.9, 0.7, 0.8], ddof=1) / np.sqrt(3))
    with pytest.warns(UserWarning, match="dropped 3 repeated run"):
        assert report.markdown_tables(doubled) == report.markdown_tables(rows)


# --- caches ----------------------------------------------------------------------------------


@pytest.mark.parametrize("content", [b"", b'{"settings": {', b"[]", b"\xff", b"[" * 5000, b'{"entries": 1}'])
def test_an_unreadable_cache_warns_and_is_recomputed(tmp_path, content):
    path = tmp_path / "viper.json"
    path.write_bytes(content)
    with pytest.warns(UserWarning, match="the cache is unreadable .*; its entries will be recomputed"):
        assert json_cache.load_json(path, {"a": 1}) == {}


def test_caches_are_replaced_atomically(tmp_path, monkeypatch):
    path = tmp_path / "ref" / "viper.json"
    json_cache.save_json(path, {"a": 1}, {"x": 1})
    assert json_cache.load_json(path, {"a": 1}) == {"x": 1} and json_cache.load_json(path, {"a": 2}) == {}

    def killed(*args):
        raise KeyboardInterrupt  # the process dies between writing the new file and the rename

    monkeypatch.setattr(atomic_files.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        json_cache.save_json(path, {"a": 1}, {"x": 2})
    monkeypatch.undo()
    assert json_cache.load_json(path, {"a": 1}) == {"x": 1} and os.listdir(path.parent) == ["viper.json"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~atomic_files._UMASK)


def test_invalid_cache_entries_are_dropped_and_recomputed(tmp_path):
    bounds = {
        "0": {"v_min": 0.1, "v_max": 0.9},
        "1": {"v_min": "x"},
        "2": [],
        "3": {"v_min": 0, "v_max": np.inf},
    }
    with pytest.warns(UserWarning, match=r"entries \['1', '2', '3'\] are not valid; they will be recomputed"):
        kept = reference_caches._drop_invalid(
            bounds, lambda k, v: reference_caches._valid_bounds(v), tmp_path / "r.json"
        )
    assert kept == {"0": bounds["0"]}
    assert reference_caches._valid_viper(to_json(Leaf(1), POTHOLE), POTHOLE)
    assert not reference_caches._valid_viper(to_json(Leaf(5)), POTHOLE)  # action out of range
    assert not reference_caches._valid_viper('{"schema": "pastel_lite/tree"', POTHOLE)


@pytest.mark.integration
def test_a_killed_sweep_with_torn_files_is_repaired_and_recomputed_on_rerun(tmp_path, capsys):
    """Run a tiny sweep, then damage everything a kill or a full disk could, and rerun it."""
    res, ref = tmp_path / "res", tmp_path / "ref"
    argv = [
        "figure2",
        "--quick",
        "--env",
        POTHOLE,
        "--n-thetas",
        "1",
        "--out",
        str(res),
        "--references",
        str(ref),
        "--no-progress",
    ]
    assert ex.main(argv) == 0
    assert "VIPER trees" not in capsys.readouterr().err  # --no-progress hides every bar
    clean = ex.read_rows(res / "runs.csv")
    caches = {p.name: json.loads(p.read_text()) for p in ref.glob("*.json")}
    assert sorted(r["method"] for r in clean) == ["PASTEL", "VIPER"]
    assert set(caches) == {"viper.json", f"{POTHOLE}.json"}
    raw = (res / "runs.csv").read_bytes()
    kept = raw[: raw.rindex(b"\n", 0, len(raw) - 1) + 1]  # every line but the last
    (res / "runs.csv").write_bytes(kept + raw[-200:-80])  # ... and the last row torn
    (ref / "viper.json").write_bytes(b"")
    (ref / f"{POTHOLE}.json").write_bytes(json.dumps(caches[f"{POTHOLE}.json"]).encode()[:100])
    with pytest.warns(UserWarning) as caught:
        assert ex.main(argv) == 0
    messages = " ".join(str(w.message) for w in caught)
    assert "moved 1 torn or malformed line(s)" in messages and messages.count("the cache is unreadable") == 2
    err = capsys.readouterr().err
    assert "VIPER trees" not in err and "references" not in err
    again = ex.read_rows(res / "runs.csv")
    assert len(again) == 2 and _without_seconds(again) == _without_seconds(clean)  # the torn run was redone
    assert {p.name: json.loads(p.read_text()) for p in ref.glob("*.json")} == caches  # recomputed identically
    assert (res / "runs.csv.damaged").read_bytes() == raw[-200:-80] + b"\n"


def _without_seconds(rows: list[dict]) -> dict[str, dict]:
    return {r["method"]: {k: v for k, v in r.items() if k != "seconds"} for r in rows}


# --- configuration and command line ----------------------------------------------------------


@pytest.mark.parametrize(
    "args, message",
    [
        (["--jobs", "0"], "argument --jobs: 0 workers would run nothing"),
        (["--jobs", "two"], "argument --jobs: expected an integer, got 'two'"),
        (["--n-thetas", "-1"], r"argument --n-thetas: expected 1\.\.35, got -1"),
        (["--n-thetas", "36"], r"argument --n-thetas: expected 1\.\.35, got 36"),
        (["--seeds", "-1"], r"argument --seeds: expected 1\.\.10000, got -1"),
        (["--seeds", "0"], r"argument --seeds: expected 1\.\.10000, got 0"),
        (["--seeds", "2.5"], "argument --seeds: expected an integer, got '2.5'"),
        (["--backend", "nope"], "argument --backend: unknown joblib backend 'nope'; use one of dask, loky"),
        (["--out", ""], "argument --out: expected a folder path, got an empty string"),
        (["--references", __file__], "argument --references: .* is a file; pass a folder"),
        (["--env", "Nope-v0"], "argument --env: invalid choice: 'Nope-v0'"),
    ],
)
def test_the_command_line_refuses_nonsense_with_an_argparse_error(args, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as stop:
        ex.main(["table3", "--quick", "--out", str(tmp_path / "res"), *args])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and re.search(message, err) and "Traceback" not in err
    assert not (tmp_path / "res").exists()  # nothing ran


def test_configs_and_run_all_refuse_empty_grids():
    with pytest.raises(ValueError, match=r"n_thetas must be None \(all 35\) or an int >= 1, got 0"):
        ex.ExperimentConfig(n_thetas=0)
    with pytest.raises(ValueError, match=r"seeds must be a non-empty tuple of ints >= 0, got \(\)"):
        ex.ExperimentConfig(seeds=())
    with pytest.raises(ValueError, match=r"seeds must be .* got \(-1,\)"):
        ex.ExperimentConfig(seeds=(-1,))
    with pytest.raises(ValueError, match="jobs must be a non-zero int"):
        ex.run_all("table3", [POTHOLE], ex.ExperimentConfig.quick(), None, None, jobs=0)  # type: ignore
