"""Kill a small experiment sweep at random moments, rerun it each time, and check that no result is lost.

    .venv/bin/python scripts/sweep_kill_harness.py [--kills 20] [--seed 0] [--work DIR]

Runs the tiny grid (`table3 --quick --env PotholeWorld-v0 --n-thetas 3 --seeds 1`: a VIPER tree,
three reference bounds, 21 runs) once without interruption into DIR/clean, timing its start-up
(until the first row) and its time per row. Then, into DIR/killed: start the same command and
SIGKILL it at a random moment of its progress, that is after 0, 1 or 2 new rows (at random) plus
a random part of a row's time (the first kill point of each rerun falls anywhere in its start-up:
imports, the VIPER tree, the reference EAs, the cache writes). After each kill it checks that
runs.csv reads (every line a whole row, no run twice, every row equal to the clean one) and that
every cache is whole JSON; after `--kills` kills it runs the command to the end. Passes (exit 0)
when the killed folder ends with exactly the clean folder's rows: the same keys, the same values
in every column but `seconds`. Prints one line per kill and a summary.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from pastel_lite import experiments as ex
from pastel_lite.tree_formats import loads

ROOT = Path(__file__).resolve().parents[1]
GRID = ["table3", "--quick", "--env", "PotholeWorld-v0", "--n-thetas", "3", "--seeds", "1", "--no-progress"]


def command(folder: Path) -> list[str]:
    """The sweep's command line, writing results and references under `folder`."""
    return [
        sys.executable,
        "-m",
        "pastel_lite.experiments",
        *GRID,
        "--out",
        str(folder / "results"),
        "--references",
        str(folder / "references"),
    ]


def start(folder: Path) -> subprocess.Popen:
    """Start the sweep in its own process group (so the kill reaches any worker it started)."""
    log = (folder / "output.log").open("ab")
    return subprocess.Popen(
        command(folder), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )


def lines_in(folder: Path) -> int:
    """The number of complete lines in the folder's runs.csv (header included), 0 if there is none."""
    path = folder / "results" / "runs.csv"
    return path.read_bytes().count(b"\n") if path.exists() else 0


def run_until(process: subprocess.Popen, folder: Path, new_rows: int, extra: float) -> tuple[bool, float]:
    """Let `process` append `new_rows` rows, then run `extra` seconds more and SIGKILL it.

    Returns `(killed, seconds it ran)`; `killed` is False when it finished first.
    """
    began, target = time.perf_counter(), max(lines_in(folder), 1) + new_rows
    deadline = None if new_rows else began + extra
    while process.poll() is None:
        now = time.perf_counter()
        if deadline is None and lines_in(folder) >= target:
            deadline = now + extra
        if deadline is not None and now >= deadline:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            return True, now - began
        time.sleep(0.02)
    return False, time.perf_counter() - began


def first_row_time(process: subprocess.Popen, folder: Path) -> tuple[float, float]:
    """Wait for `process`; return `(seconds until its first row, seconds in all)`."""
    began, first = time.perf_counter(), None
    while process.poll() is None:
        if first is None and lines_in(folder) >= 2:
            first = time.perf_counter() - began
        time.sleep(0.02)
    total = time.perf_counter() - began
    return (total if first is None else first), total


def rows_of(folder: Path) -> tuple[list[dict], int]:
    """Return the rows of the folder's runs.csv and how many bad lines reading skipped (and warned about)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = ex.read_rows(folder / "results" / "runs.csv")
    return rows, sum("torn or malformed" in str(w.message) for w in caught)


def readable(path: Path) -> bool:
    """True if the cache file at `path` is whole JSON (the caches are replaced atomically)."""
    try:
        loads(path.read_bytes())
    except ValueError:
        return False
    return True


def comparable(rows: list[dict]) -> dict[tuple[str, ...], dict]:
    """Key -> the row without `seconds` (the only column that may differ between two runs of one job)."""
    return {tuple(r[c] for c in ex.KEY_COLUMNS): {c: v for c, v in r.items() if c != "seconds"} for r in rows}


def main() -> int:
    """Run the harness; return 0 when the killed sweep ends with exactly the clean sweep's rows."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=20, help="how many times to kill the sweep (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random kill delays")
    parser.add_argument("--work", type=Path, help="working folder (default: a new temporary folder)")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="sweep_kill_"))
    clean, killed = work / "clean", work / "killed"
    for folder in (clean, killed):
        folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    process = start(clean)
    startup, duration = first_row_time(process, clean)
    if process.returncode != 0:
        print(f"the uninterrupted sweep failed; see {clean / 'output.log'}")
        return 1
    expected = comparable(rows_of(clean)[0])
    per_row = (duration - startup) / max(len(expected) - 1, 1)
    print(
        f"uninterrupted sweep: {len(expected)} rows in {duration:.1f} s (first row after {startup:.1f} s, "
        f"then {per_row:.1f} s per row) in {work}"
    )

    problems, torn_seen, finished_early, k, noop = [], 0, 0, 0, None
    while k < args.kills and k + finished_early < 3 * args.kills:
        new_rows = 0 if noop is not None else int(rng.integers(0, 3))  # all rows done: none to wait for
        extra = float(rng.uniform(0.0, noop or (startup if new_rows == 0 else per_row)))
        was_killed, ran = run_until(start(killed), killed, new_rows, extra)
        k += was_killed
        if not was_killed:
            finished_early += 1
            done = len(rows_of(killed)[0]) == len(expected)
            noop = ran if done else None  # how long a rerun with nothing left to do takes
        rows, torn = rows_of(killed)
        torn_seen += torn
        keys = [tuple(r[c] for c in ex.KEY_COLUMNS) for r in rows]
        if len(set(keys)) != len(keys):
            problems.append(f"kill {k}: a run appears twice")
        wrong = [key for key, row in comparable(rows).items() if row != expected.get(key)]
        if wrong:
            problems.append(f"kill {k}: rows differ from the clean sweep: {wrong}")
        caches = sorted((killed / "references").glob("*.json"))
        unreadable = [c.name for c in caches if not readable(c)]
        if unreadable:
            problems.append(f"kill {k}: unreadable cache(s) {unreadable}")
        when = f"after {new_rows} new row(s) + {extra:4.1f} s" if was_killed else "none: it finished first"
        print(
            f"kill {k:2d} ({when}, ran {ran:5.1f} s): {len(rows):2d} rows on disk, {torn} torn line(s) "
            f"skipped, {len(caches)} cache file(s), all readable: {not unreadable}"
        )
    final = start(killed)
    if final.wait() != 0:
        problems.append(f"the final rerun failed; see {killed / 'output.log'}")
    got = comparable(rows_of(killed)[0])
    if got != expected:
        missing, surplus = sorted(set(expected) - set(got)), sorted(set(got) - set(expected))
        differ = sorted(key for key in set(got) & set(expected) if got[key] != expected[key])
        problems.append(f"final rows differ: missing {missing}, extra {surplus}, different values {differ}")
    damaged = killed / "results" / "runs.csv.damaged"
    moved = len(damaged.read_bytes().splitlines()) if damaged.exists() else 0
    stray = len(list(killed.rglob("*.tmp")))
    print(
        f"\n{k} kills ({finished_early} more reruns finished before their kill point), "
        f"{torn_seen} torn line(s) seen, {moved} line(s) moved to runs.csv.damaged, {stray} temporary "
        f"file(s) left; final rows {len(got)} / {len(expected)} expected, identical except seconds: "
        f"{got == expected}"
    )
    for problem in problems:
        print("PROBLEM:", problem)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
