"""How PASTEL picks the next question: the pair-selection rules and the tiers they share.

A rule scores candidate pairs, lower asked first (`PairRule.scores`), by `PastelConfig.selection`:

- "direction" (the default): minus the mutual information between the answer and theta's
  direction alone, the part of theta that ranks trees (`posterior.direction_information`; the
  scale, the person's consistency, is averaged over);
- "information" (PASTEL-INFO): minus the mutual information between the answer and theta under
  the particle posterior, scale included (`posterior.answer_information`, BALD, Houlsby et al. 2011);
- "cosine": the paper's Eq. 7, the mean cosine similarity between the two hypothetical Eq. 8
  updates "a wins" and "b wins" of every estimate (`pair_scores`);
- "random" (PASTEL-CSS): uniform draws from the run's `RANDOM_PAIR` stream of query t.

Which pairs a rule chooses among (`next_pair`): the pool is the Pareto front (all candidates
with `pareto=False`, or when the front is a single tree, `pair_pool`). With `distinct`, only
pairs a person can tell apart that were not asked before (`distinct.eligible_pairs`): the pool's,
else those joining a pool tree to any candidate, else any candidate's. When none is left, or
without `distinct`, the tiers of `lowest_fresh_pair`: pairs not asked yet, then asked ones, then
pairs of identical feature rows. Ties go to the first pair in lexicographic order.
Cosine similarity with a zero vector is 0 (as in scikit-learn's `cosine_similarity`).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite import seeding
from pastel_lite._numeric import as_finite, sigmoid
from pastel_lite.distinct import Behaviour, eligible_pairs
from pastel_lite.posterior import TOP, Particles, answer_information, direction_information
from pastel_lite.trees import Tree

RULES = ("information", "direction", "cosine", "random")
"""The values of `PastelConfig.selection`."""
_CHUNK = 1 << 20  # pair x estimate x feature entries scored at once by Eq. 7 (bounds memory)


def _checked(estimates: ArrayLike, F: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The estimates (n, d) and features (m, d) as finite float arrays with the same d."""
    E = as_finite(estimates, "estimates", "(n, d)", ndim=2)
    d = E.shape[1]
    F = as_finite(F, "F", f"(m, {d})", ndim=2)
    if F.shape[1] != d:
        raise ValueError(f"F must have shape (m, {d}) to match estimates (n, {d}), got {F.shape}")
    return E, F


def _eta(eta: float) -> float:
    if not (math.isfinite(eta) and eta > 0):
        raise ValueError(f"eta must be a finite number > 0, got {eta}")
    return float(eta)


# --- Eq. 7: the pair whose two hypothetical answers move the estimates furthest apart ----------


def _pair_cosines(E: np.ndarray, diff: np.ndarray, eta: float) -> np.ndarray:
    """Mean over estimates (n, d) of cos(theta^(a), theta^(b)) per difference row: (P, d) -> (P,)."""
    s = sigmoid(diff @ E.T)[:, :, None]  # (P, n, 1): each estimate's P(a wins)
    step = diff[:, None, :]  # (P, 1, d)
    theta_a = E + eta * (1.0 - s) * step  # Eq. 8 with o = 1
    theta_b = E + eta * (0.0 - s) * step  # Eq. 8 with o = 0
    dot = np.sum(theta_a * theta_b, axis=2)
    norms = np.linalg.norm(theta_a, axis=2) * np.linalg.norm(theta_b, axis=2)
    cos = np.divide(dot, norms, out=np.zeros_like(dot), where=norms > 0)
    return np.clip(cos, -1.0, 1.0).mean(axis=1)


def _chunked_cosines(E: np.ndarray, F: np.ndarray, pairs: np.ndarray, eta: float) -> np.ndarray:
    """`_pair_cosines` of the `pairs` of rows of `F`, ~1e6 pair x estimate x feature entries at a time."""
    step = max(1, _CHUNK // E.size)
    scores = np.empty(len(pairs))
    for lo in range(0, len(pairs), step):
        chunk = pairs[lo : lo + step]
        scores[lo : lo + step] = _pair_cosines(E, F[chunk[:, 0]] - F[chunk[:, 1]], eta)
    return scores


def pair_scores(estimates: ArrayLike, F: ArrayLike, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the pairs `(P, 2)` (i < k, lexicographic) of rows of `F` (m, d) and their Eq. 7 score.

    The score (P,) is the mean cosine similarity between the two hypothetical updates; lower
    means the answer would move the estimates further apart. Cost O(m^2 n d) time; memory is
    bounded by scoring ~1e6 pair x estimate x feature entries at a time.
    """
    E, F = _checked(estimates, F)
    pairs = np.stack(np.triu_indices(F.shape[0], k=1), axis=1)
    return pairs, _chunked_cosines(E, F, pairs, _eta(eta))


def diff_scores(estimates: ArrayLike, F: ArrayLike, pairs: ArrayLike, eta: float) -> np.ndarray:
    """Return the (P,) Eq. 7 score of the rows `pairs` (P, 2) of `F` (m, d), as `pair_scores` does."""
    E, F = _checked(estimates, F)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    if len(pairs) and not (0 <= pairs.min() and pairs.max() < len(F)):
        raise ValueError(
            f"pairs must hold row indices of F in 0..{len(F) - 1}, got {pairs.min()}..{pairs.max()}"
        )
    return _chunked_cosines(E, F, pairs, _eta(eta))


def select_pair(
    estimates: ArrayLike, F: ArrayLike, eta: float, asked: Iterable[tuple[int, int]] = ()
) -> tuple[int, int]:
    """Return the pair `(i, k)`, i < k, of rows of `F` (m, d) to ask about next (paper Eq. 7).

    The pair with the lowest mean cosine similarity between `theta^(a)` (a wins) and
    `theta^(b)` (b wins), each one Eq. 8 step of size `eta`, in the tiers of `lowest_fresh_pair`.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2 or F.shape[0] < 2:
        raise ValueError(f"F must have shape (m, d) with m >= 2 rows to pick a pair, got {F.shape}")
    pairs, scores = pair_scores(estimates, F, eta)
    return lowest_fresh_pair(pairs, scores, F, asked)


# --- information and random, over all pairs of rows ---------------------------------------------


def select_pair_information(
    particles: Particles,
    weights: ArrayLike,
    F: ArrayLike,
    asked: Iterable[tuple[int, int]] = (),
    top: int = TOP,
    direction: bool = False,
) -> tuple[int, int]:
    """Return the pair `(i, k)`, i < k, of rows of `F` (m, d) whose answer is most informative.

    The mutual information over the `top` heaviest particles, in the tiers of `lowest_fresh_pair`:
    about theta (`posterior.answer_information`), or with `direction` about theta's direction
    alone (`posterior.direction_information`).
    """
    F = as_finite(F, "F", "(m, d)", ndim=2)
    if F.shape[0] < 2:
        raise ValueError(f"F must have shape (m, d) with m >= 2 rows to pick a pair, got {F.shape}")
    pairs = np.stack(np.triu_indices(F.shape[0], k=1), axis=1)
    information = direction_information if direction else answer_information
    info = information(particles, weights, F[pairs[:, 0]] - F[pairs[:, 1]], top)
    return lowest_fresh_pair(pairs, -info, F, asked)


def select_pair_random(m: int, asked: Iterable[tuple[int, int]], rng: np.random.Generator) -> tuple[int, int]:
    """Return a pair `(i, k)`, i < k, of `0..m-1` drawn uniformly among those not in `asked` (any if none)."""
    pairs = np.stack(np.triu_indices(m, k=1), axis=1)
    done = {tuple(sorted(p)) for p in asked}
    fresh = [j for j, (a, b) in enumerate(pairs) if (a, b) not in done] or range(len(pairs))
    i, k = pairs[int(rng.choice(fresh))]
    return int(i), int(k)


# --- the tiers ------------------------------------------------------------------------------------


def lowest_fresh_pair(
    pairs: np.ndarray, scores: np.ndarray, F: np.ndarray, asked: Iterable[tuple[int, int]] = ()
) -> tuple[int, int]:
    """Return the pair `(i, k)` of `pairs` (P, 2) with the lowest `scores` (P,) among the best tier.

    Tiers: pairs not in `asked` (unordered), then asked ones, then pairs of identical rows of `F`
    (no information). Ties go to the first pair.
    """
    m = F.shape[0]
    tier = np.zeros(len(pairs), dtype=int)  # 0 fresh, 1 asked before, 2 identical rows
    asked_keys = []
    for pair in asked:
        i, k = sorted(int(x) for x in pair)
        if i == k or not 0 <= i < m or not 0 <= k < m:
            raise ValueError(
                f"asked pair {tuple(pair)} must hold two different row indices of F (0..{m - 1})"
            )
        asked_keys.append(i * m + k)
    tier[np.isin(pairs[:, 0] * m + pairs[:, 1], asked_keys)] = 1
    tier[np.all(F[pairs[:, 0]] == F[pairs[:, 1]], axis=1)] = 2
    best = np.where(tier == tier.min(), scores, np.inf)
    i, k = pairs[int(np.argmin(best))]
    return int(i), int(k)


def pair_pool(front: np.ndarray, m: int, pareto: bool = True) -> np.ndarray:
    """Return the candidate indices pairs come from: `front`, or all `m` if not `pareto` or |front| < 2."""
    return front if pareto and len(front) >= 2 else np.arange(m)


@dataclass(frozen=True, eq=False)
class PairRule:
    """One query's rule (`rule` in `RULES`) with what it reads: the run's estimates, posterior and stream.

    `estimates` (N, d) and `eta` serve "cosine"; `particles` and their (P,) `weights` serve
    "information" and "direction" (None otherwise); `seed` and `t` key the "random" rule's stream.
    """

    rule: str
    estimates: np.ndarray
    eta: float
    particles: Particles | None
    weights: np.ndarray | None
    seed: int
    t: int

    def scores(self, F: np.ndarray, pairs: np.ndarray) -> np.ndarray:
        """Return the (P,) scores of the rows `pairs` (P, 2) of `F` (m, d), lower asked first."""
        if self.rule == "information":
            return -answer_information(self.particles, self.weights, F[pairs[:, 0]] - F[pairs[:, 1]])
        if self.rule == "direction":
            return -direction_information(self.particles, self.weights, F[pairs[:, 0]] - F[pairs[:, 1]])
        if self.rule == "cosine":
            return diff_scores(self.estimates, F, pairs, self.eta)
        # random: the argmin of uniform draws is a uniform pick among the pairs
        return seeding.stream(self.seed, seeding.RANDOM_PAIR, self.t).random(len(pairs))

    def select(self, F: np.ndarray, asked: Iterable[tuple[int, int]]) -> tuple[int, int]:
        """Return the pair `(i, k)` of rows of `F` (m, d) the rule picks, in `lowest_fresh_pair`'s tiers."""
        if self.rule == "information":
            return select_pair_information(self.particles, self.weights, F, asked)
        if self.rule == "direction":
            return select_pair_information(self.particles, self.weights, F, asked, direction=True)
        if self.rule == "cosine":
            return select_pair(self.estimates, F, self.eta, asked)
        return select_pair_random(len(F), asked, seeding.stream(self.seed, seeding.RANDOM_PAIR, self.t))


def next_pair(
    rule: PairRule,
    F: np.ndarray,
    pool: np.ndarray,
    asked: Collection[frozenset[int]],
    behaviour: Behaviour | None = None,
    candidates: Sequence[Tree] = (),
) -> tuple[int, int]:
    """Return the candidate indices `(a, b)` of the next query from `pool` (see the module docstring).

    `F` (m, d) are the candidates' features, `asked` the candidate pairs asked so far; with a
    `behaviour` (and the `candidates` it acts for), only pairs a person can tell apart come first.
    """
    m = len(F)
    if behaviour is not None:
        pairs = eligible_pairs(behaviour, candidates, F, pool, asked)
        if not len(pairs) and len(pool) < m:
            everyone = eligible_pairs(behaviour, candidates, F, np.arange(m), asked)
            near = everyone[np.isin(everyone, pool).any(axis=1)]  # a front tree against any other
            pairs = near if len(near) else everyone
        if len(pairs):
            a, b = pairs[int(np.argmin(rule.scores(F, pairs)))]
            return int(a), int(b)
    local = {int(c): j for j, c in enumerate(pool)}
    asked_in_pool = [tuple(local[c] for c in pair) for pair in asked if all(c in local for c in pair)]
    i, k = rule.select(F[pool], asked_in_pool)
    return int(pool[i]), int(pool[k])
