"""What asking about the direction alone costs: `direction_information` beside `answer_information`.

Both score every pair of a pool by the mutual information of its answer, over the 512 heaviest of
32,768 particles (`posterior.TOP`) with weights from 20 Bradley–Terry answers. `answer_information`
is about theta (one sigmoid and its entropy per pair and particle); `direction_information` is about
theta's direction alone, its chance averaged over 8 scales, read from a table of cubic pieces
(`PastelConfig(selection="direction")`). The pools: a PASTEL front (28 trees, 378 pairs), a
larger front (64 trees, 2,016 pairs) and PASTEL-PFF's whole population (180 trees, 16,110 pairs).
Each is timed side by side in one process, alternating, best of `--rounds` rounds of 5 calls; the
exact sum over the 8 scales (8 sigmoids per entry) is timed once for scale.

    .venv/bin/python benchmarks/pair_information.py [--rounds 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from pastel_lite._numeric import sigmoid
from pastel_lite.posterior import (
    DIRECTION_SCALES,
    TOP,
    Particles,
    _top,
    answer_entropy,
    answer_information,
    direction_information,
    draw_particles,
    posterior_weights,
    weighted_quantiles,
)


def exact_direction_information(particles: Particles, w: np.ndarray, diffs: np.ndarray) -> np.ndarray:
    """The definition `direction_information` tabulates: 8 sigmoids per pair and particle."""
    thetas, wt = _top(particles, w, TOP)
    size = thetas.sum(axis=1)
    levels = (np.arange(DIRECTION_SCALES) + 0.5) / DIRECTION_SCALES
    atoms = weighted_quantiles(size[:, None], wt, levels)[:, 0]
    z = diffs @ (thetas / size[:, None]).T
    q = np.mean([sigmoid(a * z) for a in atoms], axis=0)
    return answer_entropy(q @ wt) - answer_entropy(q) @ wt


def seconds(
    rule: Callable[..., np.ndarray], particles: Particles, w: np.ndarray, diffs: np.ndarray, calls: int = 5
) -> float:
    """Seconds per call of `rule(particles, w, diffs)`, over one round of `calls` calls."""
    start = time.perf_counter()
    for _ in range(calls):
        rule(particles, w, diffs)
    return (time.perf_counter() - start) / calls


def main() -> None:
    """Print each pool's seconds per call of both rules, their ratio, and the largest difference
    between the table and the exact sum."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    particles = draw_particles(32768, 4, rng)
    theta = np.array([0.4, 0.1, 0.3, 0.2])
    asked = rng.uniform(-1, 1, size=(20, 4)) * 0.5
    answers = (rng.random(20) < sigmoid(10 * asked @ theta)).astype(float)
    w = posterior_weights(particles, asked, answers)
    print("pool (trees, pairs) | answer_information ms | direction_information ms | ratio", end=" | ")
    print("exact 8-scale ms | table error")
    for trees in (28, 64, 180):
        F = rng.uniform(0, 1, size=(trees, 4))
        i, k = np.triu_indices(trees, k=1)
        diffs = F[i] - F[k]
        plain, direction = [], []
        for _ in range(args.rounds):  # alternating, so both see the same machine
            plain.append(seconds(answer_information, particles, w, diffs))
            direction.append(seconds(direction_information, particles, w, diffs))
        exact = seconds(exact_direction_information, particles, w, diffs, calls=1)
        error = np.abs(
            direction_information(particles, w, diffs) - exact_direction_information(particles, w, diffs)
        )
        a, b = min(plain), min(direction)
        print(
            f"({trees}, {len(diffs):,}) | {1e3 * a:.1f} | {1e3 * b:.1f} | {b / a:.2f}x | "
            f"{1e3 * exact:.0f} | {error.max():.1e}"
        )


if __name__ == "__main__":
    main()
