"""Sweeps scale out: a dask cluster gives loky's results cell for cell, an enclosing joblib config is
obeyed, and backends that cannot stream still hand results back chunk by chunk."""

import os
import threading

import pytest
from joblib import delayed, parallel_config

from pastel_lite import experiments as ex
from pastel_lite.envs import POTHOLE

TINY = ["table2", "--quick", "--env", POTHOLE, "--n-thetas", "1", "--no-progress"]
"""The quick grid cut to one preference on PotholeWorld: PASTEL, RDPS and VIPER in three noise regimes."""

# Each test starts worker processes or a cluster: `make test-integration` runs them.
pytestmark = pytest.mark.integration


def _cells(path):
    """The results CSV's rows without their run times, in a fixed order."""
    rows = [{k: v for k, v in r.items() if k != "seconds"} for r in ex.read_rows(path)]
    return sorted(rows, key=lambda r: tuple(r[c] for c in ex.KEY_COLUMNS))


def test_a_dask_local_cluster_gives_lokys_results_cell_for_cell(tmp_path, capsys):
    loky, dask = tmp_path / "loky", tmp_path / "dask"
    assert ex.main([*TINY, "--jobs", "2", "--out", str(loky), "--references", str(loky / "ref")]) == 0
    assert (
        ex.main(
            [*TINY, "--jobs", "2", "--backend", "dask", "--out", str(dask), "--references", str(dask / "ref")]
        )
        == 0
    )
    assert "running on a dask LocalCluster of 2 workers" in capsys.readouterr().out
    cells = _cells(loky / "runs.csv")
    assert len(cells) == 9 and {r["regime"] for r in cells} == {"beta10", "eps0.05", "eps0.25"}
    assert _cells(dask / "runs.csv") == cells
    for name in ("viper.json", f"{POTHOLE}.json"):  # the caches the workers filled agree too
        assert (dask / "ref" / name).read_text() == (loky / "ref" / name).read_text()


def _where(_: int) -> tuple[int, str]:
    return os.getpid(), threading.current_thread().name


def test_an_enclosing_parallel_config_chooses_the_backend():
    main = os.getpid(), threading.current_thread().name
    with parallel_config(backend="threading", n_jobs=2):
        inside = list(ex.as_finished()(delayed(_where)(i) for i in range(6)))
    assert {pid for pid, _ in inside} == {main[0]} and main[1] not in {name for _, name in inside}
    away = list(ex.as_finished(2)(delayed(_where)(i) for i in range(6)))  # joblib's default: loky processes
    assert main[0] not in {pid for pid, _ in away}


def test_backends_that_cannot_stream_return_results_in_chunks_of_two_per_worker():
    pulled = []

    def calls():
        for i in range(10):
            pulled.append(i)
            yield delayed(abs)(-i)

    results = ex.as_finished(2, "multiprocessing")(calls())
    first = next(results)
    assert first == 0 and len(pulled) == 4  # the first chunk only: nothing else was submitted yet
    assert [first, *results] == list(range(10))


def test_a_sweep_on_multiprocessing_keeps_every_row(tmp_path):
    out = tmp_path / "mp"
    argv = [
        "figure2",
        "--quick",
        "--env",
        POTHOLE,
        "--n-thetas",
        "1",
        "--no-progress",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--references",
        str(out / "ref"),
    ]
    assert ex.main([*argv, "--backend", "multiprocessing"]) == 0
    assert sorted(r["method"] for r in ex.read_rows(out / "runs.csv")) == ["PASTEL", "VIPER"]


def test_a_scheduler_needs_a_cluster_backend(capsys):
    with pytest.raises(SystemExit):
        ex.main(["figure2", "--quick", "--scheduler", "tcp://127.0.0.1:8786"])
    assert "--scheduler needs --backend dask or --backend ray" in capsys.readouterr().err
    with pytest.raises(ValueError, match="a scheduler address needs backend dask or ray"):
        with ex.cluster("loky", "tcp://127.0.0.1:8786"):
            pass


def test_a_scheduler_address_runs_the_calls_on_that_cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as running:
        with ex.cluster("dask", running.scheduler_address) as where:
            assert where == f"dask scheduler {running.scheduler_address}"
            ran = list(ex.as_finished(None, "dask")(delayed(_where)(i) for i in range(4)))
    assert len(ran) == 4 and os.getpid() not in {pid for pid, _ in ran}  # in the workers, not here
