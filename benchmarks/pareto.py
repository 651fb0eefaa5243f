"""Time `pareto_front` and report front sizes, for uniform points and for an all-front worst case.

.venv/bin/python benchmarks/pareto.py
"""

from __future__ import annotations

import time

import numpy as np

from pastel_lite.pareto import pareto_front


def best_time(F: np.ndarray, repeats: int = 3) -> tuple[float, int]:
    """Return the fastest of `repeats` runs in seconds and the front size."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        front = pareto_front(F)
        times.append(time.perf_counter() - start)
    return min(times), len(front)


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'points':<28}{'n':>7}{'front':>7}{'seconds':>10}")
    for n in (100, 1_000, 10_000, 100_000):
        seconds, k = best_time(rng.random((n, 4)))
        print(f"{'uniform [0,1]^4':<28}{n:>7}{k:>7}{seconds:>10.4f}")
    for n in (1_000, 10_000):
        seconds, k = best_time(rng.dirichlet(np.ones(4), size=n), repeats=1)
        print(f"{'simplex (every row on front)':<28}{n:>7}{k:>7}{seconds:>10.4f}")


if __name__ == "__main__":
    main()
