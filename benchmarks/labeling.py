"""Latency of the labelling session: seconds from an answer to the next pair (targets below).

For both envs with the default `PastelConfig`, a simulated user answers a headless
`LabelingSession` and we time `session.answer(...)` (log + fsync, update, EA generation, next
pair) three ways: `direct` (the step runs after the answer), `speculative` (the session computes
the next state for each possible answer while the user "reads" for `--think` seconds), and
`widget` (a click through `comparison_widget` on a speculating session until the next pair is
shown: trees, behaviour pictures, features, plot and confidence drawn; the widget draws the
speculated next pairs while the user reads). The targets are for `widget`.
Usage: `python benchmarks/labeling.py [--queries N] [--think S] [--env ID ...]`.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pastel_lite.envs import ENV_IDS
from pastel_lite.session import LabelingSession
from pastel_lite.users import SimulatedUser
from pastel_lite.widgets import comparison_widget

MEDIAN_TARGET, P95_TARGET = 0.3, 0.6
THETA = np.array([0.5, 0.2, 0.2, 0.1])


def answer_latencies(
    env_id: str, n_queries: int | None, mode: str, think: float, seed: int = 0
) -> np.ndarray:
    """Seconds per answer, (T,), of a session answered by a Bradley-Terry user (beta 10)."""
    user = SimulatedUser(THETA, beta=10.0, rng=np.random.default_rng(seed))
    with tempfile.TemporaryDirectory() as tmp:
        session = LabelingSession(env_id, Path(tmp) / "bench.jsonl", seed=seed, speculate=mode != "direct")
        view = comparison_widget(session, background=False) if mode == "widget" else None
        limit = session.n_queries if n_queries is None else min(n_queries, session.n_queries)
        seconds = []
        while session.t < limit:
            choice = "left" if user.answer(*session.pair_features) == 1 else "right"
            if mode != "direct":
                time.sleep(think)
            start = time.perf_counter()
            if view is None:
                session.answer(choice)
                _ = session.pair  # the next pair, ready to show
            else:
                view.buttons[choice].click()
            seconds.append(time.perf_counter() - start)
        session.speculate = False
        session.close()
    return np.array(seconds)


def main() -> int:
    """Print median and p95 per env and mode; return 1 if a widget figure misses its target."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=None, help="answers per env (default: the env's T)")
    ap.add_argument("--think", type=float, default=2.0, help="seconds the simulated person reads a pair")
    ap.add_argument("--env", nargs="+", default=list(ENV_IDS))
    args = ap.parse_args()
    print(
        f"targets: median <= {MEDIAN_TARGET} s, p95 <= {P95_TARGET} s (answer -> next pair shown); "
        f"think time {args.think} s"
    )
    print(f"{'env':<18}{'mode':<13}{'answers':>8}{'median s':>10}{'p95 s':>8}{'max s':>8}")
    ok = True
    for env_id in args.env:
        for mode in ("direct", "speculative", "widget"):
            s = answer_latencies(env_id, args.queries, mode, args.think)
            median, p95 = np.median(s), np.percentile(s, 95)
            print(f"{env_id:<18}{mode:<13}{len(s):>8}{median:>10.3f}{p95:>8.3f}{s.max():>8.3f}", flush=True)
            if mode == "widget":
                ok &= bool(median <= MEDIAN_TARGET and p95 <= P95_TARGET)
    print("widget within target" if ok else "ABOVE TARGET")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
