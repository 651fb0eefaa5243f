"""Every random stream of the library, by name: one place to read where randomness comes from.

A stream is `np.random.default_rng(SeedSequence(seed, spawn_key=key))`: the same tree of
independent streams `SeedSequence(seed).spawn(...)` builds, addressed by a key instead of by the
order of spawning. So a run can be replayed from its seed alone, in any order, and two purposes
never share draws. The keys (and the base offsets below) are part of every committed result and
session log: changing one changes the numbers, so they are fixed here and tested.

Purposes of one PASTEL run (`pastel.py`), keyed `(purpose, t)` with `t` the query number:

    ESTIMATES    the N initial preference estimates (t = 0)
    ITER_PASS    PASTEL-ITER's single up-front EA pass (t = 0)
    EVOLVE       the EAs' generations after query t
    RANDOM_PAIR  the random pair (and tie-break draws) of query t
    VOTE         the ensemble vote's tie-break in the recommendation after query t
    PARTICLES    the posterior's particles (t = 0)

Apart from a run's streams:

    DISPLAY      a labelling session's left/right coin for query t (`session.py`)
    RDPS         the RDPS baseline's duels (`baselines.py`), key `(0,)`; VIPER's per-depth streams
                 (`viper_streams`) are `SeedSequence(seed).spawn(max_depth)`, keys `(0,)`..: depth 1
                 and RDPS of the same seed share a stream (kept, since the committed VIPER trees
                 come from it)
    USER         a simulated user's answers in the experiments, key `(7, theta_index)`; a
                 simulated person's lapses or skips, `(7, theta_index, 1)`
    STRONGEST    the strongest-bounds search for true preference i (`strongest_bounds.py`),
                 entropy `[REFERENCE_SEED, STRONGEST, i]`
    LIBRARY      the library's directions and EAs (`library.py`), entropy `[LIBRARY_SEED]`
    (no key)     `stream_of(seed)`: the particles a class view draws for a run that kept no
                 posterior (`student_log.posterior_of`)

Episode seeds are plain integers, not streams: `SCORE_SEED` for the metric's features,
`REFERENCE_SEED` for the reference searches, `VIPER_SEED + 1000 * seed` for VIPER's pick,
`HIDDEN_SEED` for the hidden feature a simulated person judges trees on (`person_scores`),
`LIBRARY_SEED` for the library EAs' features.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "DISPLAY",
    "ESTIMATES",
    "EVOLVE",
    "HIDDEN_SEED",
    "ITER_PASS",
    "LIBRARY_SEED",
    "PARTICLES",
    "RANDOM_PAIR",
    "RDPS",
    "REFERENCE_SEED",
    "SCORE_SEED",
    "STRONGEST",
    "USER",
    "VIPER_SEED",
    "VOTE",
    "library_stream",
    "person_stream",
    "reference_stream",
    "stream",
    "stream_of",
    "strongest_stream",
    "user_stream",
    "viper_streams",
]

# The purposes of a PASTEL run's streams: the first element of their spawn key.
ESTIMATES, ITER_PASS, EVOLVE, RANDOM_PAIR, VOTE, PARTICLES = range(6)
DISPLAY = 0x5E55  # far from the run's purposes, so the coin never shares a run's draws
RDPS = 0
USER = 7
STRONGEST = 0x57  # in the entropy list of the strongest-bounds search, after REFERENCE_SEED

SCORE_SEED = 1_000_000  # the metric's episodes (experiments.score_features)
REFERENCE_SEED = 2_000_000  # the reference EAs' episodes and streams
VIPER_SEED = 10_000  # VIPER's best-by-return episodes, + 1000 * seed
HIDDEN_SEED = 3_000_000  # the episodes a hidden-taste person judges the hidden feature on (person_scores)
LIBRARY_SEED = 4_000_000  # the library EAs' episodes and stream (library.py)


def stream(seed: int, purpose: int, *keys: int) -> np.random.Generator:
    """Return the generator of `purpose` (and `keys`, e.g. the query number) under `seed`."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(purpose, *keys)))


def viper_streams(seed: int, n: int) -> list[np.random.Generator]:
    """Return the VIPER baseline's `n` per-depth streams, depth 1 first: `SeedSequence(seed).spawn(n)`."""
    return [np.random.default_rng(child) for child in np.random.SeedSequence(seed).spawn(n)]


def stream_of(seed: int) -> np.random.Generator:
    """Return the root stream of `seed` (no spawn key; `np.random.default_rng(seed)` draws the same)."""
    return np.random.default_rng(np.random.SeedSequence(seed))


def strongest_stream(theta_index: int) -> np.random.Generator:
    """Return the strongest-bounds search's stream for true preference `theta_index`."""
    return np.random.default_rng(np.random.SeedSequence([REFERENCE_SEED, STRONGEST, theta_index]))


def library_stream() -> np.random.Generator:
    """Return the stream of the library's directions and EAs (one library per env, each from it)."""
    return np.random.default_rng(np.random.SeedSequence([LIBRARY_SEED]))


def person_stream(seed: int, theta_index: int) -> np.random.Generator:
    """Return the second stream of a simulated person (its lapses or skips), apart from its answers'."""
    return stream(seed, USER, theta_index, 1)


def user_stream(seed: int, theta_index: int) -> np.random.Generator:
    """Return the simulated user's stream for run `seed` on preference vector `theta_index`."""
    return stream(seed, USER, theta_index)


def reference_stream(theta: Sequence[float] | np.ndarray, sign: float, pair: int = 0) -> np.random.Generator:
    """Return the stream of reference EA pair `pair` for `sign * theta`.

    Its entropy is `REFERENCE_SEED`, theta in units of 1e-6, the sign, then `pair` repeated `pair`
    times (so pair 0's streams are those a single pair had before a second pair was added).
    """
    rounded = np.round(np.asarray(theta, dtype=float) * 1e6).astype(int).tolist()
    entropy = [REFERENCE_SEED, *rounded, int(sign > 0), *[pair] * pair]
    return np.random.default_rng(np.random.SeedSequence(entropy))
