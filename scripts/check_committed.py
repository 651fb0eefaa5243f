"""Check that committed results and shipped session logs still reproduce bit for bit.

Reruns a few committed rows of pastel_lite/data/results/runs.csv, of the paper's grid and of the
people's (in a scratch copy, with the committed reference bounds and VIPER trees), and compares
every column but `seconds` (the `tree` column as a tree: CartPole rows committed before its
observations took Gymnasium's names carry the old names, which `from_json` still reads; an empty
`curve_utility`, from rows committed before it was recorded, is not compared); then
replays every shipped session log (the example sessions and the example class), which checks that
each logged pair and both trees shown are what the code proposes today.

Usage: .venv/bin/python scripts/check_committed.py [--rows ENV/METHOD/REGIME/THETA/SEED ...]
Exits 1 on any difference. Takes about a minute for the default rows.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from pastel_lite.classroom import replay_log
from pastel_lite.data_files import shipped
from pastel_lite.runs_file import KEY_COLUMNS, read_rows, write_rows
from pastel_lite.tree_formats import from_json

DEFAULT_ROWS = [
    "CartPole-v1/PASTEL/beta10/18/0",
    "CartPole-v1/RDPS/beta10/3/2",
    "CartPole-v1/VIPER/beta10/7/1",
    "PotholeWorld-v0/PASTEL/eps0.25/5/1",
    "PotholeWorld-v0/PASTEL-EQ7/beta10/3/1",
    "PotholeWorld-v0/PASTEL-ITER/beta10/20/2",
    "CartPole-v1/PASTEL-PFF/beta10/5/0",
    "CartPole-v1/PASTEL-EQ7/skip0.25/9/2",
    "PotholeWorld-v0/PASTEL-FORGET/drift/4/1",
    "CartPole-v1/PASTEL-FORGET/beta10/12/1",
    "CartPole-v1/PASTEL-INFO/beta10/23/2",
    "PotholeWorld-v0/PASTEL-INFO/eps0.25/6/0",
    "CartPole-v1/PASTEL/beta10/30/1",
    "CartPole-v1/PASTEL-NOLIB/beta10/18/0",
    "CartPole-v1/PASTEL/hidden/8/1",
    "PotholeWorld-v0/PASTEL-EQ7/satisficer/14/2",
]


def _names(text: str) -> str:
    return "obs_names " + ",".join(json.loads(text)["obs_names"])


def rerun_rows(keys: list[tuple[str, ...]]) -> list[str]:
    """Rerun the committed rows `keys` in a scratch copy; return one line per differing row."""
    results, references = Path(shipped("results")), Path(shipped("references"))
    with tempfile.TemporaryDirectory() as scratch:
        out, refs = Path(scratch) / "results", Path(scratch) / "references"
        shutil.copytree(results, out)
        shutil.copytree(references, refs)
        rows = read_rows(out / "runs.csv")
        committed = {tuple(r[c] for c in KEY_COLUMNS): r for r in rows}
        missing = [k for k in keys if k not in committed]
        if missing:
            raise SystemExit(f"not committed rows: {missing}; pass keys as ENV/METHOD/REGIME/THETA/SEED")
        write_rows(out / "runs.csv", [r for r in rows if tuple(r[c] for c in KEY_COLUMNS) not in keys])
        for sweep in ("all", "people"):  # the paper's grid, then the people's (each reruns only its own)
            command = [sys.executable, "-m", "pastel_lite.experiments", sweep, "--jobs", "2"]
            command += ["--out", str(out), "--references", str(refs)]
            subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        again = {tuple(r[c] for c in KEY_COLUMNS): r for r in read_rows(out / "runs.csv")}
    problems = []
    for key in keys:
        old, new = committed[key], again.get(key)
        if new is None:
            problems.append(f"{'/'.join(key)}: not rerun")
            continue
        unrecorded = {"curve_utility"} if old.get("curve_utility") == "" else set()  # rows from before it
        differ = [c for c in old if c not in {"seconds", "tree", *unrecorded} and old[c] != new[c]]
        if from_json(old["tree"]) != from_json(new["tree"]):
            differ.append("tree")
        note = ""
        if "tree" not in differ and old["tree"] != new["tree"]:  # the same tree, other metadata
            note = f" (same tree; committed text has {_names(old['tree'])}, now {_names(new['tree'])})"
        verdict = "DIFFERS in " + ", ".join(differ) if differ else "identical but seconds"
        print(f"{'/'.join(key)}: {verdict}{note}")
        for c in differ:
            print(f"  {c}: committed {old[c][:300]}\n  {c}: now       {new[c][:300]}")
        if differ:
            problems.append(f"{'/'.join(key)}: {differ}")
    return problems


def replay_shipped_logs() -> list[str]:
    """Replay every shipped session log that is meant to replay; return one line per failure."""
    problems = []
    sessions = sorted(Path(shipped("sessions")).glob("example-*.jsonl"))
    manifest = json.loads((Path(shipped("classes", "example")) / "manifest.json").read_text())
    intact = [
        Path(shipped("classes", "example")) / s["file"] for s in manifest["students"] if not s["damage"]
    ]
    for path in sessions + intact:
        try:
            state, _ = replay_log(path)
        except ValueError as exc:
            problems.append(f"{path.name}: {exc}")
            continue
        print(f"{path.name}: {state.t} answers replay with the logged pairs and trees")
    print(f"{len(sessions) + len(intact) - len(problems)} of {len(sessions) + len(intact)} logs replay")
    return problems


def main() -> int:
    """Rerun the rows, replay the logs, print what differs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="*", default=DEFAULT_ROWS, help="ENV/METHOD/REGIME/THETA/SEED")
    args = parser.parse_args()
    keys = [tuple(text.split("/")) for text in args.rows]
    if any(len(k) != len(KEY_COLUMNS) for k in keys):
        raise SystemExit("each row is ENV/METHOD/REGIME/THETA/SEED, e.g. CartPole-v1/PASTEL/beta10/18/0")
    problems = rerun_rows(keys) + replay_shipped_logs()
    for line in problems:
        print("DIFFERENT:", line)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
