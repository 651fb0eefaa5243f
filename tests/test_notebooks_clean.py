"""Notebooks reach git without outputs, and every notebook reads the quick switch.

The output check reads what git would commit: the blob staged in the index (`git show :path`),
not the working file, so a notebook that JupyterLab saved with outputs after class does not fail
`make test` as long as it is committed clean. Outside a git checkout, or for a notebook git does
not track yet, it reads the working file.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
FILTER_SCRIPT = ROOT / "scripts" / "install_git_filter.sh"


def _git(repo: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)


def committed_text(path: Path, repo: Path = ROOT) -> str:
    """Return the notebook as git would commit it: the index's blob, else the working file."""
    if shutil.which("git"):
        staged = _git(repo, "show", f":{path.relative_to(repo).as_posix()}")
        if staged.returncode == 0:
            return staged.stdout
    return path.read_text()


def dirty_cells(text: str) -> int:
    """Return how many code cells of the notebook JSON `text` carry outputs or an execution count."""
    cells = json.loads(text)["cells"]
    return sum(bool(c.get("outputs") or c.get("execution_count")) for c in cells if c["cell_type"] == "code")


def _executed(text: str) -> str:
    """`text` as JupyterLab saves it after a run: cells numbered, with output, and a language_info."""
    nb = json.loads(text)
    nb["metadata"]["language_info"] = {"name": "python", "version": "3.12.1"}
    for i, cell in enumerate(c for c in nb["cells"] if c["cell_type"] == "code"):
        cell["execution_count"] = i + 1
        cell["outputs"] = [{"name": "stdout", "output_type": "stream", "text": [f"ran cell {i + 1}\n"]}]
    return json.dumps(nb, indent=1) + "\n"


def test_notebooks_have_no_outputs():
    paths = sorted(NOTEBOOKS.glob("*.ipynb")) + sorted(NOTEBOOKS.glob("*/*.ipynb"))
    assert paths, f"no notebooks found under {NOTEBOOKS}"
    dirty = [p.relative_to(NOTEBOOKS).as_posix() for p in paths if dirty_cells(committed_text(p))]
    assert not dirty, (
        f"these notebooks would be committed with outputs: {dirty}; strip them with "
        f"`make clean-notebooks`, or `git add` them again once `make setup` has installed "
        f"the nbstripout filter"
    )


def test_every_notebook_reads_the_quick_switch():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        source = "".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"])
        assert "PASTEL_QUICK" in source, f"{path.name} does not read PASTEL_QUICK"


def test_dirty_cells_counts_outputs_and_execution_counts():
    clean = committed_text(NOTEBOOKS / "00_start_here.ipynb")
    assert dirty_cells(clean) == 0
    n_code = sum(c["cell_type"] == "code" for c in json.loads(clean)["cells"])
    assert n_code > 0 and dirty_cells(_executed(clean)) == n_code


@pytest.mark.integration
def test_the_git_filter_strips_what_jupyterlab_saved(tmp_path):
    # A teacher's checkout in miniature: a clean notebook committed, then run in JupyterLab.
    repo = tmp_path / "class"
    (repo / "notebooks").mkdir(parents=True)
    assert _git(repo, "init", "-q").returncode == 0
    _git(repo, "config", "user.email", "teacher@example.org")
    _git(repo, "config", "user.name", "Teacher")
    env = dict(os.environ, NBSTRIPOUT_PYTHON=sys.executable)
    for _ in range(2):  # idempotent
        done = subprocess.run(
            ["bash", str(FILTER_SCRIPT), str(repo)], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr
    attributes = (repo / ".git" / "info" / "attributes").read_text()
    assert attributes.count("*.ipynb filter=nbstripout") == 1

    clean = committed_text(NOTEBOOKS / "00_start_here.ipynb")
    notebook = repo / "notebooks" / "00_start_here.ipynb"
    notebook.write_text(clean)
    assert _git(repo, "add", "notebooks").returncode == 0
    assert _git(repo, "commit", "-q", "-m", "lesson").returncode == 0
    assert committed_text(notebook, repo) == clean  # a clean notebook passes through byte for byte

    notebook.write_text(_executed(clean))  # JupyterLab autosaved the outputs
    assert dirty_cells(notebook.read_text()) > 0
    assert dirty_cells(committed_text(notebook, repo)) == 0  # what git would commit is still clean
    assert _git(repo, "diff", "--name-only").stdout == ""  # git sees no change in its content
    assert _git(repo, "add", "notebooks").returncode == 0
    assert committed_text(notebook, repo) == clean  # adding it stages it stripped, as committed
    assert _git(repo, "status", "--porcelain").stdout == ""  # and there is nothing to commit
    assert dirty_cells(notebook.read_text()) > 0  # while the teacher keeps the outputs
    unfiltered = _git(repo, "-c", "filter.nbstripout.clean=cat", "add", "--renormalize", "notebooks")
    assert unfiltered.returncode == 0, unfiltered.stderr
    assert dirty_cells(committed_text(notebook, repo)) > 0  # staged without the filter: caught


@pytest.mark.integration
def test_the_filter_script_is_harmless_outside_git(tmp_path):
    env = dict(os.environ, NBSTRIPOUT_PYTHON=sys.executable, GIT_CEILING_DIRECTORIES=str(tmp_path))
    done = subprocess.run(
        ["bash", str(FILTER_SCRIPT), str(tmp_path)], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0 and "not a git checkout" in done.stdout
    assert not (tmp_path / ".git").exists()
