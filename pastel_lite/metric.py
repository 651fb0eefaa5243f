"""The paper's normalised score: `(theta @ f - v_min) / (v_max - v_min)`, clipped to [0, 1].

Every method's chosen tree is scored with the same fixed evaluation (`score_features`:
`score_episodes` episodes from seed `SCORE_SEED`), never with the adaptive estimates a run saw, so
methods compare fairly. The bounds `v_min`/`v_max` of a true preference `theta` come from
reference EAs run for `theta` and `-theta` (`reference_bounds`), cached per (env, theta) in a
references folder (docs/DESIGN.md, "Experiments and the metric"; the choices in docs/DECISIONS.md,
"The metric").
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pastel_lite import _worker_cache, seeding
from pastel_lite.envs import MAX_DEPTH, env_info
from pastel_lite.evaluate import Evaluator
from pastel_lite.evolve import generation, init_populations
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.json_cache import REFERENCES, load_cache
from pastel_lite.tree_formats import to_json
from pastel_lite.trees import Leaf, Split, Tree

__all__ = [
    "REFERENCES",
    "REFERENCE_SEED",
    "SCORE_SEED",
    "bounds_entry",
    "extreme_trees",
    "normalize",
    "normalized_score",
    "reference_bounds",
    "score_features",
    "true_preferences",
]

SCORE_SEED = seeding.SCORE_SEED
"""Base episode seed of the fixed scoring evaluation (disjoint from the runs' episodes 0..)."""
REFERENCE_SEED = seeding.REFERENCE_SEED
"""Base episode seed and stream seed of the reference EAs."""


def score_features(env_id: str, trees: Sequence[Tree], episodes: int = 100) -> np.ndarray:
    """Return the (m, 4) features of `trees` under the fixed scoring evaluation (cached)."""
    return _worker_cache.score_evaluator(env_id, episodes).features(list(trees))


def normalize(v: np.ndarray, bounds: dict) -> tuple[np.ndarray, np.ndarray]:
    """Return `(clipped, raw)`: the utilities `v` (m,) as `(v - v_min) / (v_max - v_min)`, clipped and not.

    >>> normalize(np.array([0.5, 1.5]), dict(v_min=0.0, v_max=1.0))
    (array([0.5, 1. ]), array([0.5, 1.5]))
    """
    raw = (v - bounds["v_min"]) / max(bounds["v_max"] - bounds["v_min"], 1e-12)
    return np.clip(raw, 0.0, 1.0), raw


def extreme_trees(env_id: str) -> list[Tree]:
    """Return the structural corner trees the reference EAs also start from.

    Every leaf, and for each observation variable the full tree at the depth cap that splits only
    on it (thresholds at quantiles of the oracle data, actions cycling through the action set,
    one tree per rotation): the extremes of the structural and explanation features (simplicity
    0, one variable used), which an EA grown from Π0 rarely reaches.
    """
    info, data = env_info(env_id), _worker_cache.population(env_id).dataset
    n_leaves = 2 ** MAX_DEPTH[info.env_id]

    def full(feature: int, thresholds: np.ndarray, shift: int, lo: int, hi: int) -> Tree:
        if lo == hi:
            return Leaf((lo + shift) % info.n_actions)
        mid = (lo + hi) // 2
        return Split(
            feature,
            float(thresholds[mid]),
            full(feature, thresholds, shift, lo, mid),
            full(feature, thresholds, shift, mid + 1, hi),
        )

    trees: list[Tree] = [Leaf(a) for a in range(info.n_actions)]
    for f in range(info.obs_dim):
        thresholds = np.unique(np.quantile(data.obs[:, f], np.linspace(0.02, 0.98, n_leaves - 1)))
        if len(thresholds) == n_leaves - 1:  # distinct thresholds: no split is unreachable
            trees += [full(f, thresholds, shift, 0, n_leaves - 1) for shift in range(info.n_actions)]
    return trees


def reference_bounds(
    env_id: str, theta: np.ndarray, config: ExperimentConfig, known: Sequence[Tree] = ()
) -> dict:
    """Return `{"v_min", "v_max", ...}` for `theta` from reference EAs with `theta` and `-theta`.

    Two pairs of EAs (for `theta` and `-theta`): one starts from Π0, `known` (e.g. the VIPER
    trees) and `extreme_trees(env_id)`, the other from Π0 and `known` alone, because the corner
    trees can hold an EA in place. The bounds are the max and min of `theta @ f` (fixed scoring
    evaluation) over the seeds and all four EAs' final populations.
    """
    theta = np.asarray(theta, dtype=float)
    dataset = _worker_cache.population(env_id).dataset
    plain = list(dict.fromkeys(list(_worker_cache.population(env_id).trees) + list(known)))
    cornered = list(dict.fromkeys(plain + extreme_trees(env_id)))
    evaluator = Evaluator(env_id, seed=REFERENCE_SEED)
    pool = list(cornered)
    for pair, seeds in enumerate((cornered, plain)):
        for sign in (1.0, -1.0):
            rng = seeding.reference_stream(theta, sign, pair)
            pops = init_populations(
                sign * theta[None], seeds, evaluator.features(seeds), config.reference.population
            )
            for _ in range(config.reference.generations):
                pops, _best = generation(sign * theta[None], pops, evaluator, dataset, rng, config.reference)
            pool.extend(pops[0])
    pool = list(dict.fromkeys(pool))
    v = score_features(env_id, pool, config.score_episodes) @ theta
    return bounds_entry(env_id, theta, pool, v, int(np.argmax(v)), int(np.argmin(v)))


def bounds_entry(
    env_id: str, theta: np.ndarray, pool: Sequence[Tree], v: np.ndarray, hi: int, lo: int
) -> dict:
    """Return the bounds entry of `theta`: `v_max = v[hi]`, `v_min = v[lo]` and their trees in `pool`.

    `v` (m,) holds `theta @ f` of `pool`'s trees; the caller picks `hi` and `lo` (how ties break).
    """
    return dict(
        theta=theta.tolist(),
        v_max=float(v[hi]),
        v_min=float(v[lo]),
        tree_max=to_json(pool[hi], env_id),
        tree_min=to_json(pool[lo], env_id),
    )


def normalized_score(
    env_id: str,
    theta: np.ndarray,
    tree: Tree,
    config: ExperimentConfig | None = None,
    references: Path = REFERENCES,
) -> float:
    """Return `tree`'s score in [0, 1] under `theta` (d,): `(v - v_min) / (v_max - v_min)`, clipped.

    Bounds come from the cache in `references` (else the shipped one) when `theta` is one of
    `true_preferences()` and the cache matches `config`; otherwise the reference EAs run now
    (without the VIPER trees among their seeds). Nothing is written.
    """
    config = config or ExperimentConfig()
    theta = np.asarray(theta, dtype=float)
    matches = np.flatnonzero(np.all(np.isclose(true_preferences(), theta), axis=1))
    entries = load_cache(Path(references) / f"{env_id}.json", config.settings())
    if matches.size and str(int(matches[0])) in entries:
        bounds = entries[str(int(matches[0]))]
    else:
        bounds = reference_bounds(env_id, theta, config)
    return float(normalize(score_features(env_id, [tree], config.score_episodes) @ theta, bounds)[0][0])
