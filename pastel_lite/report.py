"""The experiments' report (docs/DESIGN.md, "Experiments and the metric"): tables beside the paper's, plots.

Pure functions of the results CSV's rows (`runs_file.read_rows`), so the report can be rebuilt
from the shipped `pastel_lite/data/results/runs.csv` without rerunning anything. The parts: the
tables (`tables`), the figures (`figures`, the only part that touches matplotlib) and the README's
results block (`readme_block`); their names are re-exported here. From the command line:

    python -m pastel_lite.report readme [--csv CSV] [--readme README] [--check]
    python -m pastel_lite.report tables --results FOLDER   # rewrite FOLDER's tables and figures
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pastel_lite.atomic_files import write_atomic
from pastel_lite.envs import ENV_IDS
from pastel_lite.experiment_grid import ABLATIONS, PEOPLE, REGIME_LABELS
from pastel_lite.figures import curves_figure, figure2, save_figure
from pastel_lite.people_table import people_table
from pastel_lite.readme_block import (
    README_END,
    README_START,
    TARGET,
    paired_difference,
    readme_results,
    replace_results_block,
    score_episodes_of,
    theta_means,
)
from pastel_lite.rescoring import rescored
from pastel_lite.runs_file import KEY_COLUMNS, read_rows
from pastel_lite.strongest_bounds import SearchSettings, load_strongest
from pastel_lite.tables import (
    PAPER,
    best_known_scores,
    curves_table,
    markdown_tables,
    mean_se,
    queries_to_match,
    queries_to_reach,
    summarize,
    unique_rows,
)

if TYPE_CHECKING:
    from pastel_lite.experiment_config import ExperimentConfig

__all__ = [
    "ABLATIONS",
    "KEY_COLUMNS",
    "PAPER",
    "README_END",
    "README_START",
    "REGIME_LABELS",
    "TARGET",
    "best_known_scores",
    "curves_table",
    "main",
    "markdown_tables",
    "mean_se",
    "paired_difference",
    "queries_to_match",
    "queries_to_reach",
    "readme_results",
    "replace_results_block",
    "summarize",
    "theta_means",
    "unique_rows",
    "write_atomic",
    "write_report",
]


def write_report(
    rows: Sequence[dict], out: Path, config: ExperimentConfig | None = None, strongest: dict | None = None
) -> list[Path]:
    """Write the Markdown tables, `config.json`, Figure 2 and the learning curves of `rows` into `out`.

    With `strongest` (`strongest_bounds.load_strongest()`), final scores use those bounds and the
    sweep's are shown beside them (`rescoring.rescored`). Each file is replaced atomically; returns
    the paths of every file written, in that order (`config.json` only with a `config`, the figures
    only when some row has a known env).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = rescored(unique_rows(rows), strongest or {})
    written = []
    tables = markdown_tables(rows)
    if any(r["regime"] in PEOPLE for r in rows):
        tables["people.md"] = people_table(rows)
    for name, text in tables.items():
        write_atomic(out / name, text)
        written.append(out / name)
    if config is not None:
        write_atomic(out / "config.json", json.dumps(config.as_dict(), indent=1, default=str) + "\n")
        written.append(out / "config.json")
    stats = summarize(rows)
    envs = [e for e in ENV_IDS if any(k[0] == e for k in stats)]
    if not envs:
        return written
    save_figure(figure2(rows, envs), out / "figure2.png")
    save_figure(curves_figure(stats, envs), out / "curves.png")
    return written + [out / "figure2.png", out / "curves.png"]


def strongest_for(results: Path) -> dict:
    """The shipped strongest bounds, for a results folder scored with the same evaluation (else none)."""
    return load_strongest() if score_episodes_of(results) == SearchSettings().score_episodes else {}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: regenerate the README's results block, or a results folder's tables and figures."""
    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(
        prog="python -m pastel_lite.report",
        description="Regenerate the README's results block (readme), or the tables and figures of a "
        "results folder (tables), from a results CSV.",
    )
    parser.add_argument("command", choices=["readme", "tables"])
    parser.add_argument("--csv", type=Path, default=root / "pastel_lite" / "data" / "results" / "runs.csv")
    parser.add_argument("--readme", type=Path, default=root / "README.md")
    parser.add_argument("--check", action="store_true", help="exit 1 if the README's block is out of date")
    parser.add_argument(
        "--results",
        type=Path,
        metavar="FOLDER",
        help="tables: the results folder whose runs.csv is read and whose tables and figures are rewritten",
    )
    args = parser.parse_args(argv)
    if args.command == "tables":
        if args.results is None or not (args.results / "runs.csv").is_file():
            parser.error("tables needs --results FOLDER, a folder with a runs.csv")
        written = write_report(
            read_rows(args.results / "runs.csv"), args.results, strongest=strongest_for(args.results)
        )
        print(f"wrote {', '.join(p.name for p in written)} in {args.results} from its runs.csv")
        return 0
    text = args.readme.read_text()
    new = replace_results_block(text, readme_results(args.csv, strongest_for(args.csv.parent)))
    if args.check:
        print(f"{args.readme}: results block " + ("up to date" if new == text else "out of date"))
        return int(new != text)
    args.readme.write_text(new)
    print(f"{args.readme}: results block regenerated from {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
