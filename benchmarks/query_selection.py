"""Does Eq. 7 query selection learn a hidden theta faster than random pairs? (issue 3 target)

Setting: 60 candidates with features uniform in [0, 1]^4, a hidden theta on the simplex
(Dirichlet(1, 1, 1, 1)), a Bradley–Terry user with beta = 10, N = 8 estimates, 40 queries.
Metric: cosine between the mean estimate and theta after the last query, averaged over 20
hidden thetas. Both methods see the same candidates, initial estimates and user random numbers.

    .venv/bin/python benchmarks/query_selection.py          # the target numbers
    .venv/bin/python benchmarks/query_selection.py --grid   # plus a few alpha / eta values
    .venv/bin/python benchmarks/query_selection.py --n-theta 200   # the gain beyond the noise
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pastel_lite.estimates import cosine_to, init_estimates, mean_estimate, select_pair, update
from pastel_lite.users import SimulatedUser


def learning_curve(
    seed: int,
    selection: str,
    alpha: float,
    eta: float,
    m: int = 60,
    queries: int = 40,
    n_estimates: int = 8,
    beta: float = 10.0,
    skip_asked: bool = True,
) -> np.ndarray:
    """Return the (queries,) cosine of the mean estimate to the hidden theta after each query."""
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]
    theta = streams[0].dirichlet(np.ones(4))
    F = streams[1].random((m, 4))
    estimates = init_estimates(n_estimates, 4, streams[2])
    user = SimulatedUser(theta, beta, streams[3])
    asked: list[tuple[int, int]] = []
    curve = np.empty(queries)
    for t in range(queries):
        if selection == "cosine":
            i, k = select_pair(estimates, F, eta, asked if skip_asked else ())
        else:
            i, k = streams[4].choice(m, size=2, replace=False)
        estimates = update(estimates, F[i], F[k], user.answer(F[i], F[k]), alpha)
        asked.append((int(i), int(k)))
        curve[t] = cosine_to(mean_estimate(estimates), theta)
    return curve


def curves(selection: str, alpha: float, eta: float, n_theta: int = 20, **kw) -> np.ndarray:
    """Return (n_theta, queries) learning curves, hidden theta `s` drawn from seed `s`."""
    return np.array([learning_curve(s, selection, alpha, eta, **kw) for s in range(n_theta)])


def report(label: str, cos: np.ndarray, rnd: np.ndarray, at: tuple[int, ...] = (40,)) -> None:
    """Print mean cosines of both methods after `at` queries and their paired difference."""
    for t in at:
        c, r = cos[:, t - 1], rnd[:, t - 1]
        diff = c - r
        print(
            f"{label:<26} after {t:>2} queries: cosine-selection {c.mean():.3f}   random {r.mean():.3f}   "
            f"paired diff {diff.mean():+.3f} ± {diff.std(ddof=1) / np.sqrt(len(diff)):.3f} (s.e.)   "
            f"wins {np.sum(diff > 0)}/{len(diff)}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, default=1.0)
    parser.add_argument("--eta", type=float, default=0.1)
    parser.add_argument("--n-theta", type=int, default=20)
    parser.add_argument("--grid", action="store_true", help="also try a few alpha and eta values")
    args = parser.parse_args()
    start = time.perf_counter()
    rnd = curves("random", args.alpha, args.eta, args.n_theta)
    cos = curves("cosine", args.alpha, args.eta, args.n_theta)
    print(f"mean estimate's cosine to theta, {args.n_theta} hidden thetas")
    report(f"alpha={args.alpha:g} eta={args.eta:g}", cos, rnd, at=(5, 10, 20, 40))
    if args.grid:
        for alpha in (0.3, 1.0, 3.0):
            rnd = curves("random", alpha, 1.0, args.n_theta)
            for eta in (0.01, 0.1, 1.0, 10.0):
                report(f"alpha={alpha:g} eta={eta:g}", curves("cosine", alpha, eta, args.n_theta), rnd)
        rnd = curves("random", args.alpha, args.eta, args.n_theta)
        no_skip = curves("cosine", args.alpha, args.eta, args.n_theta, skip_asked=False)
        report("asked pairs NOT skipped", no_skip, rnd)
    print(f"({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
