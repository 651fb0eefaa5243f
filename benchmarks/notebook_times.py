"""How long each teaching notebook takes, in full mode and in quick mode (the CI mode).

Runs every numbered notebook in `notebooks/` top to bottom with nbclient in a fresh kernel, once
with PASTEL_QUICK=0 and once with PASTEL_QUICK=1 (both headless: PASTEL_HEADLESS=1, so no session
log is written outside a scratch folder), and prints a Markdown table: code cells, seconds in
full mode, seconds in quick mode, and the sum. Targets: each notebook <= 60 s in full mode and the
sequence <= 5 minutes. `--quick-only` / `--full-only` skip one mode; `--only 03 07` runs some notebooks.

    .venv/bin/python benchmarks/notebook_times.py
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def run_seconds(path: Path, quick: bool) -> float:
    """Execute the notebook at `path` in a fresh kernel; return the wall time in seconds."""
    nb = nbformat.read(path, as_version=4)
    os.environ.update(PASTEL_QUICK="1" if quick else "0", PASTEL_HEADLESS="1")
    start = time.perf_counter()
    NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    return time.perf_counter() - start


def main() -> None:
    """Print the table for the numbered notebooks (or those named by --only)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick-only", action="store_true", help="skip the full-mode runs")
    parser.add_argument("--full-only", action="store_true", help="skip the quick-mode runs")
    parser.add_argument("--only", nargs="*", help="notebook number prefixes, e.g. 03 07")
    args = parser.parse_args()
    paths = sorted(
        p for p in NOTEBOOKS.glob("[0-9][0-9]_*.ipynb") if not args.only or p.name[:2] in args.only
    )
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    print("| notebook | code cells | full s | quick s |\n|---|---:|---:|---:|")
    total_full = total_quick = 0.0
    for path in paths:
        cells = sum(c.cell_type == "code" for c in nbformat.read(path, as_version=4).cells)
        full = None if args.quick_only else run_seconds(path, quick=False)
        quick = None if args.full_only else run_seconds(path, quick=True)
        total_full += full or 0.0
        total_quick += quick or 0.0
        shown = ["-" if t is None else f"{t:.1f}" for t in (full, quick)]
        print(f"| {path.stem} | {cells} | {shown[0]} | {shown[1]} |", flush=True)
    sums = [
        "-" if skip else f"{t:.1f}"
        for skip, t in ((args.quick_only, total_full), (args.full_only, total_quick))
    ]
    print(f"| **sequence** | | {sums[0]} | {sums[1]} |")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
