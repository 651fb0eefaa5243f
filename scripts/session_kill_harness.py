"""Kill -9 a process answering a labelling session, again and again, and count lost answers.

Each round forks a child that resumes the log and answers (now and then undoes) as fast as it
can, reporting the answers it holds after every call that returned (acknowledged). The parent
kills it with SIGKILL at a random moment (while it resumes, appends, fsyncs or rewrites), then
resumes the log itself and compares: the log must hold exactly the acknowledged answers, or those
plus the answer in flight, or those minus the undo in flight. Anything else counts as lost.

    python scripts/session_kill_harness.py [--kills 200] [--seed 0]

POSIX only (os.fork, SIGKILL). Prints one summary line per 50 kills and the totals.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import select
import signal
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from pastel_lite.envs import POTHOLE
from pastel_lite.pastel import PastelConfig
from pastel_lite.session import LabelingSession

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=12, use_ea=False)
"""Short logs without the EA: each replay is quick, so more kills fit in a run, and more of them
land in the log writes rather than in the EA's computation."""


def child(log: Path, seed: int, report: int) -> None:
    """Resume `log`, then answer or undo at random forever, writing the choices held after each call."""
    rng = np.random.default_rng(seed)
    session = LabelingSession.resume(log)
    while True:
        if session.t and (session.done or rng.random() < 0.2):
            session.undo()
        else:
            session.answer(str(rng.choice(["left", "right", "same"])))
        os.write(report, (json.dumps([a.choice for a in session.history]) + "\n").encode())


def one_kill(log: Path, seed: int, rng: np.random.Generator) -> tuple[list[str] | None, int]:
    """Fork a child on `log` and kill it at a random moment; its last acknowledged choices, and calls.

    The kill comes after 0-4 acknowledged calls, at a random point of the next one (or of the
    resume), so kills land in every phase whatever the machine's speed.
    """
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(read_end)
        try:
            child(log, seed, write_end)
        finally:
            os._exit(1)
    os.close(write_end)
    wanted, buffer, reports = int(rng.integers(0, 5)), b"", []
    began = last = time.perf_counter()
    while len(reports) < wanted and time.perf_counter() - began < 60:
        if select.select([read_end], [], [], 0.05)[0]:
            buffer += os.read(read_end, 65536)
            *lines, buffer = buffer.split(b"\n")
            reports += [json.loads(line) for line in lines]
            last = time.perf_counter() if lines else last
    step = (last - began) / max(len(reports), 1) if reports else 0.3
    time.sleep(float(rng.uniform(0.0, 1.5 * step)))
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    with os.fdopen(read_end, "rb") as fh:
        buffer += fh.read()
    reports += [json.loads(line) for line in buffer.split(b"\n") if line.endswith(b"]")]
    return (reports[-1] if reports else None), len(reports)


def main() -> None:
    """Run the kills and print the counts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.kills < 1:
        parser.error("--kills must be at least 1")
    rng = np.random.default_rng(args.seed)
    folder = Path(tempfile.mkdtemp(prefix="session-kills-"))
    log, logs = folder / "log-0.jsonl", 1
    LabelingSession(POTHOLE, log, seed=0, config=CONFIG).close()
    held: list[str] = []
    counts = {
        "kills": 0,
        "acknowledged calls": 0,
        "lost": 0,
        "unresumable": 0,
        "answer in flight landed": 0,
        "undo in flight landed": 0,
        "cut-off tails set apart": 0,
        "temp files a kill left": 0,
        "temp files after resume": 0,
    }
    start = time.perf_counter()
    for k in range(args.kills):
        acked, n_reports = one_kill(log, args.seed * 100_000 + k, rng)
        counts["kills"] += 1
        counts["acknowledged calls"] += n_reports
        if acked is not None:
            held = acked
        counts["temp files a kill left"] += len(list(folder.glob("*.tmp")))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                resumed = LabelingSession.resume(log)
            except ValueError as exc:
                counts["unresumable"] += 1
                print(f"kill {k}: the log cannot be resumed: {exc}", file=sys.stderr)
                break
        counts["cut-off tails set apart"] += sum("cut off" in str(w.message) for w in caught)
        counts["temp files after resume"] += len(list(folder.glob("*.tmp")))
        now = [a.choice for a in resumed.history]
        if now == held[:-1] and held:
            counts["undo in flight landed"] += 1
        elif now[:-1] == held and len(now) == len(held) + 1:
            counts["answer in flight landed"] += 1
        elif now != held:
            common = next((i for i, (a, b) in enumerate(zip(now, held)) if a != b), min(len(now), len(held)))
            counts["lost"] += len(held) - common
            print(f"kill {k}: acknowledged {held}, the log holds {now}", file=sys.stderr)
        held = now
        done = resumed.done
        resumed.close()
        if done:
            log, logs, held = folder / f"log-{logs}.jsonl", logs + 1, []
            LabelingSession(POTHOLE, log, seed=logs, config=CONFIG).close()
        if (k + 1) % 50 == 0:
            print(f"{k + 1} kills, {time.perf_counter() - start:.0f} s: {counts}", flush=True)
    print(f"logs {logs} in {folder}; totals: {json.dumps(counts)}")


if __name__ == "__main__":
    main()
