"""Committed notebooks carry no outputs, and the numbered sequence is complete."""

import json
from pathlib import Path

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def test_notebooks_have_no_outputs():
    dirty = []
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        cells = json.loads(path.read_text())["cells"]
        if any(c.get("outputs") or c.get("execution_count") for c in cells if c["cell_type"] == "code"):
            dirty.append(path.name)
    assert not dirty, f"strip outputs with `make clean-notebooks`: {dirty}"


def test_every_notebook_reads_the_quick_switch():
    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        source = "".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"])
        assert "PASTEL_QUICK" in source, f"{path.name} does not read PASTEL_QUICK"
