"""`make test-ray`: the tiny quick sweep on a local ray instance equals loky's, cell for cell.

Not collected by `make test` (ray is large and not a test requirement): `make test-ray` installs ray
into .venv and runs this file.
"""

from pastel_lite import experiments as ex
from pastel_lite.envs import POTHOLE

TINY = ["table2", "--quick", "--env", POTHOLE, "--n-thetas", "1", "--no-progress", "--jobs", "2"]


def _cells(path):
    """The results CSV's rows without their run times, in a fixed order."""
    rows = [{k: v for k, v in r.items() if k != "seconds"} for r in ex.read_rows(path)]
    return sorted(rows, key=lambda r: tuple(r[c] for c in ex.KEY_COLUMNS))


def test_a_local_ray_gives_lokys_results_cell_for_cell(tmp_path, capsys):
    import ray

    loky, on_ray = tmp_path / "loky", tmp_path / "ray"
    assert ex.main([*TINY, "--out", str(loky), "--references", str(loky / "ref")]) == 0
    assert (
        ex.main([*TINY, "--backend", "ray", "--out", str(on_ray), "--references", str(on_ray / "ref")]) == 0
    )
    assert "running on a local ray instance" in capsys.readouterr().out and not ray.is_initialized()
    cells = _cells(loky / "runs.csv")
    assert len(cells) == 9 and _cells(on_ray / "runs.csv") == cells
