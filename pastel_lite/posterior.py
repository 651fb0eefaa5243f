"""A particle approximation of the Bradley–Terry posterior over the user's preference.

The ensemble of `estimates.py` steers the EAs; this module's posterior tells `selection.py` which
pair is most informative to ask, and decides which tree to recommend. Each particle is a
preference `theta = scale * direction`: the direction is uniform on the simplex (true preferences
are non-negative, and only their direction ranks trees), the scale is log-uniform (it is the
user's consistency: `beta * |theta|_1` of `users.SimulatedUser`, unknown to the learner). An
answer `o` on a pair with feature difference `f_a - f_b` multiplies each particle's weight by its
Bradley–Terry likelihood `sigmoid(theta @ diff)^o (1 - ...)^(1 - o)`.

- `answer_information` is how much an answer on a pair tells about `theta`: the mutual
  information between the answer and the particle (BALD, Houlsby et al. 2011); the rule that asks
  the most informative pair is in `pastel_lite.selection`. `direction_information` is how much it
  tells about `theta`'s direction alone, the part that ranks trees.
- `expected_scores` is each tree's posterior mean of its normalised utility among the candidates,
  `(v - min v) / (max v - min v)` per particle: the score the experiments measure, with the
  candidates standing in for the reference bounds. `recommend_expected` takes its argmax.
- For the person labelling: `share_quantiles` (the uncertainty of each feature's share of weight),
  `recommendation_confidence` (how sure the posterior is that a tree is as good as the best),
  `answer_probability` (the answer it expects on a pair) and `answer_entropy` (how uncertain an
  answer with a given chance is).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite._numeric import as_finite, sigmoid

_CHUNK = 1 << 22  # pair x particle entries scored at once in `answer_information` (bounds memory)
TOP = 512
"""Heaviest particles that pair choice and recommendation average over (docs/DECISIONS.md, "EA
generations per query")."""


@dataclass(frozen=True, eq=False)
class Particles:
    """Prior draws `thetas[p] = scales[p] * directions[p]`: (P, d) directions, (P,) scales."""

    directions: np.ndarray
    scales: np.ndarray
    thetas: np.ndarray = field(init=False, repr=False)
    """The (P, d) particles themselves."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "thetas", self.directions * self.scales[:, None])

    def __len__(self) -> int:
        return len(self.scales)

    def __repr__(self) -> str:
        return f"Particles({len(self)} x {self.directions.shape[1]})"


def draw_particles(
    n: int,
    d: int,
    rng: np.random.Generator,
    scales: tuple[float, float] = (1.0, 100.0),
    concentration: float = 1.0,
) -> Particles:
    """Return `n` prior particles in `d` dims: Dirichlet(`concentration`) directions, log-uniform `scales`.

    With features in [0, 1], scale 1 is a user who barely prefers the better of two trees, scale
    100 one who never errs; a `SimulatedUser` with `beta = 10` and `sum(theta) = 1` has scale 10.
    `concentration` 1 (the default) is uniform on the simplex; below 1 favours directions near its
    faces (preferences that ignore some features).
    """
    if n < 1 or d < 1:
        raise ValueError(f"need n >= 1 particles and d >= 1 features, got n={n}, d={d}")
    lo, hi = (float(s) for s in scales)
    if not 0 < lo <= hi:
        raise ValueError(f"scales must be (low, high) with 0 < low <= high, got {scales}")
    if not concentration > 0:
        raise ValueError(f"concentration must be > 0 (1 is uniform on the simplex), got {concentration}")
    directions = rng.dirichlet(np.full(d, float(concentration)), size=n)
    return Particles(directions, np.exp(rng.uniform(np.log(lo), np.log(hi), size=n)))


def log_likelihood(
    particles: Particles, diffs: ArrayLike, answers: ArrayLike, counts: ArrayLike | None = None
) -> np.ndarray:
    """Return the (P,) log-likelihood of the answers `answers` (T,) on pairs with `diffs` (T, d).

    `counts` (T,) weighs each answer's term (default 1 each; `PastelConfig.answer_counts`).
    """
    D = as_finite(diffs, "diffs", "(T, d)", ndim=2)
    O = as_finite(answers, "answers", "(T,)", ndim=1)
    if D.shape != (len(O), particles.directions.shape[1]):
        raise ValueError(
            f"need diffs of shape (T, {particles.directions.shape[1]}) and T answers, "
            f"got diffs {D.shape} and {len(O)} answers"
        )
    z = particles.thetas @ D.T  # (P, T); log-likelihood of o is o z - log(1 + e^z)
    terms = O * z - np.logaddexp(0.0, z)
    if counts is None:
        return np.sum(terms, axis=1)
    C = as_finite(counts, "counts", "(T,)", ndim=1)
    if len(C) != len(O):
        raise ValueError(f"need one count per answer, got {len(C)} counts for {len(O)} answers")
    return terms @ C


def normalise(log_weights: ArrayLike) -> np.ndarray:
    """Return weights proportional to `exp(log_weights)` that sum to 1."""
    log_w = np.asarray(log_weights, dtype=float)
    w = np.exp(log_w - log_w.max())
    return w / w.sum()


def posterior_weights(
    particles: Particles, diffs: ArrayLike, answers: ArrayLike, counts: ArrayLike | None = None
) -> np.ndarray:
    """Return the (P,) normalised posterior weights after the answers `answers` (T,) on `diffs` (T, d),
    each counted `counts` (default 1)."""
    return normalise(log_likelihood(particles, diffs, answers, counts))


def _heaviest(weights: np.ndarray, top: int) -> np.ndarray:
    """Return the indices of the `top` largest `weights`, largest first, ties in index order.

    The first `top` of `np.argsort(-weights, kind="stable")`, found by partitioning first: only
    the weights at least as large as the `top`-th (ties included, so the order is the same) are
    sorted.
    """
    neg = -np.asarray(weights, dtype=float)
    if not 0 < top < len(neg) or np.isnan(neg).any():
        return np.argsort(neg, kind="stable")[:top]
    kth = np.partition(neg, top - 1)[top - 1]
    candidates = np.flatnonzero(neg <= kth)  # every index the full sort puts first, ties in index order
    return candidates[np.argsort(neg[candidates], kind="stable")][:top]


def _top(particles: Particles, weights: np.ndarray, top: int) -> tuple[np.ndarray, np.ndarray]:
    """The `top` heaviest particles (P', d) and their renormalised weights (P',)."""
    keep = _heaviest(weights, top)
    return particles.thetas[keep], weights[keep] / weights[keep].sum()


def answer_entropy(p: ArrayLike) -> np.ndarray:
    """Return the entropy (nats) of an answer that prefers the first tree with chance `p` (clipped to
    [1e-12, 1 - 1e-12])."""
    q = np.clip(p, 1e-12, 1.0 - 1e-12)
    return -(q * np.log(q) + (1.0 - q) * np.log1p(-q))


def answer_information(
    particles: Particles, weights: ArrayLike, diffs: ArrayLike, top: int = TOP
) -> np.ndarray:
    """Return the (P_pairs,) mutual information (nats) between the answer on each `diffs` row and theta.

    `H(E[p]) - E[H(p)]` with `p = sigmoid(theta @ diff)`, over the `top` heaviest particles
    (renormalised; before any answer, the first `top` draws). Memory is bounded by scoring ~4e6
    pair x particle entries at a time.
    """
    D = as_finite(diffs, "diffs", "(pairs, d)", ndim=2)
    thetas, w = _top(particles, np.asarray(weights, dtype=float), top)
    out = np.empty(len(D))
    step = max(1, _CHUNK // len(w))
    rows = min(step, len(D))
    p, h = np.empty((rows, len(w))), np.empty((rows, len(w)))  # reused by every chunk
    for lo in range(0, len(D), step):
        m = min(step, len(D) - lo)
        np.matmul(D[lo : lo + m], thetas.T, out=p[:m])  # (chunk, P')
        _sigmoid_and_entropy(p[:m].reshape(-1), h[:m].reshape(-1))
        out[lo : lo + m] = answer_entropy(p[:m] @ w) - h[:m] @ w
    return out


_BLOCK = 1 << 14
"""Entries `_sigmoid_and_entropy` works on at a time: its scratch arrays stay in the CPU's cache."""


def _sigmoid_and_entropy(z: np.ndarray, h: np.ndarray) -> None:
    """Overwrite `z` (n,) with `sigmoid(z)` and fill `h` with the entropy (nats) of `sigmoid(z)`, blockwise.

    With `a = |z|` and `e = exp(-a)`, the entropy of `sigmoid(z)` is `log1p(e) + a e / (1 + e)` and
    `sigmoid(z)` is `1 - e / (1 + e)` for `z >= 0`, `e / (1 + e)` below: two transcendental calls
    per entry instead of the five of `sigmoid` then `answer_entropy`, the same values to rounding (tested),
    and no clipping (the formula is exact where `answer_entropy` would have clipped `p` at 1e-12). Every
    ufunc writes into a preallocated block, so `answer_information`'s elementwise work runs in cache
    and allocates nothing per chunk (docs/DECISIONS.md, "Pair information with two transcendentals").
    """
    n = len(z)
    e, t, u = (np.empty(min(_BLOCK, n)) for _ in range(3))
    upper = np.empty(min(_BLOCK, n), dtype=bool)
    for lo in range(0, n, _BLOCK):
        x, hx = z[lo : lo + _BLOCK], h[lo : lo + _BLOCK]
        ex, tx, ux, up = e[: len(x)], t[: len(x)], u[: len(x)], upper[: len(x)]
        np.greater_equal(x, 0.0, out=up)
        np.abs(x, out=tx)  # a
        np.negative(tx, out=ex)
        np.exp(ex, out=ex)  # e = exp(-a)
        np.log1p(ex, out=hx)
        np.add(ex, 1.0, out=ux)
        np.divide(ex, ux, out=ex)  # r = e / (1 + e) = sigmoid(-a)
        np.multiply(tx, ex, out=tx)
        np.add(hx, tx, out=hx)  # entropy = log1p(e) + a r
        np.subtract(1.0, ex, out=ux)
        np.copyto(x, ex)
        np.copyto(x, ux, where=up)  # sigmoid(z) = 1 - r for z >= 0, r below


DIRECTION_SCALES = 8
"""Scales the answer's chance is averaged over in `direction_information`: the weighted quantiles
at levels (k + 1/2) / 8 of the heaviest particles' scales."""
_TABLE_STEP = 0.05
"""Largest `a * dz` of `direction_information`'s table: its cubic pieces are then within ~1e-9 of
the exact sums (the error grows as `(a dz)^4`); `_TABLE_MAX` intervals at most."""
_TABLE_MAX = 1 << 16


def direction_information(
    particles: Particles, weights: ArrayLike, diffs: ArrayLike, top: int = TOP, scales: int = DIRECTION_SCALES
) -> np.ndarray:
    """Return the (P_pairs,) mutual information (nats) between the answer on each `diffs` row and
    theta's direction alone.

    The scale of `theta = scale * direction` is the person's consistency: it ranks no tree. Under a
    direction the answer's chance is `mean_k sigmoid(a_k z)`, `z = direction @ diff`, over `scales`
    atoms `a_k` (the weighted quantiles at levels `(k + 1/2) / scales` of the `top` heaviest
    particles' scales), and the information is `H(E[p]) - E[H(p)]` over those particles. The chance
    and its entropy are functions of `z` alone, so both are tabulated on `[-max |diff|, max |diff|]`
    (directions lie on the simplex, so `|z|` is at most that) as cubic Hermite pieces, from their
    values and exact derivatives, and read block by block in cache: a few operations per pair and
    particle instead of `scales` sigmoids, within 1e-7 nats of the exact sums (tested).
    """
    D = as_finite(diffs, "diffs", "(pairs, d)", ndim=2)
    if scales < 1:
        raise ValueError(f"scales must be at least 1, got {scales}")
    thetas, w = _top(particles, np.asarray(weights, dtype=float), top)
    size = thetas.sum(axis=1)
    if (size <= 0).any():
        raise ValueError("every particle needs a positive scale (theta's weights summing to more than 0)")
    atoms = weighted_quantiles(size[:, None], w, (np.arange(scales) + 0.5) / scales)[:, 0]
    directions = thetas / size[:, None]
    bound = max(float(np.abs(D).max()) if D.size else 0.0, 1e-12)
    n = int(np.clip(np.ceil(2.0 * bound * atoms.max() / _TABLE_STEP), 256, _TABLE_MAX))
    coefficients = _direction_table(atoms, bound, n)  # (8, n)
    out = np.empty(len(D))
    rows = max(1, _BLOCK // len(w))
    z, i = np.empty((rows, len(w))), np.empty((rows, len(w)), dtype=np.intp)
    p, h, floor = np.empty((rows, len(w))), np.empty((rows, len(w))), np.empty((rows, len(w)))
    for lo in range(0, len(D), rows):
        m = min(rows, len(D) - lo)
        zm, im, pm, hm, fm = z[:m], i[:m], p[:m], h[:m], floor[:m]
        np.matmul(D[lo : lo + m], directions.T, out=zm)
        zm += bound
        zm *= n / (2.0 * bound)  # the table position of z, in [0, n]
        np.minimum(zm, n - 1, out=fm)
        np.floor(fm, out=fm)
        np.copyto(im, fm, casting="unsafe")  # the piece
        zm -= fm  # how far through it, in [0, 1]
        c = coefficients.take(im, axis=1)  # (8, m, P'): the chance's and the entropy's cubic on that piece
        for out_, k in ((pm, 0), (hm, 4)):  # Horner: c0 + t (c1 + t (c2 + t c3)), on contiguous rows
            np.multiply(zm, c[k + 3], out=out_)
            out_ += c[k + 2]
            out_ *= zm
            out_ += c[k + 1]
            out_ *= zm
            out_ += c[k]
        out[lo : lo + m] = answer_entropy(pm @ w) - hm @ w
    return out


def _direction_table(atoms: np.ndarray, bound: float, n: int) -> np.ndarray:
    """The (8, n) cubic Hermite pieces of the chance `mean_k sigmoid(a_k z)` (rows 0-3) and of its
    entropy (rows 4-7) on `n` equal intervals of `[-bound, bound]`, each in the interval's own `t` in
    [0, 1]: one row per coefficient, so a gather of all eight gives contiguous rows to evaluate."""
    grid = np.linspace(-bound, bound, n + 1)
    q = sigmoid(np.multiply.outer(grid, atoms))  # (n + 1, K)
    chance = q.mean(axis=1)
    slope = (q * (1.0 - q) * atoms).mean(axis=1)  # d chance / dz
    c = np.clip(chance, 1e-300, 1.0)
    entropy = answer_entropy(chance)
    d_entropy = (np.log1p(-np.minimum(c, 1.0 - 1e-16)) - np.log(c)) * slope  # H'(p) dp/dz
    dz = 2.0 * bound / n
    out = np.empty((8, n))
    for k, (y, dy) in enumerate(((chance, slope), (entropy, d_entropy))):
        y0, y1, m0, m1 = y[:-1], y[1:], dz * dy[:-1], dz * dy[1:]
        out[4 * k] = y0
        out[4 * k + 1] = m0
        out[4 * k + 2] = 3.0 * (y1 - y0) - 2.0 * m0 - m1
        out[4 * k + 3] = 2.0 * (y0 - y1) + m0 + m1
    return out


def answer_probability(particles: Particles, weights: ArrayLike, diff: ArrayLike, top: int = TOP) -> float:
    """Return the posterior mean chance that the answer on a pair with feature difference `diff` (d,)
    prefers its first tree, over the `top` heaviest particles (as in `answer_information`)."""
    d = as_finite(diff, "diff", "(d,)", ndim=1)
    thetas, w = _top(particles, np.asarray(weights, dtype=float), top)
    return float(w @ sigmoid(thetas @ d))


def expected_scores(particles: Particles, weights: ArrayLike, F: ArrayLike, top: int = TOP) -> np.ndarray:
    """Return the (m,) posterior mean of each row's normalised utility among the rows of `F` (m, d).

    Per particle (the `top` heaviest) the utilities `F @ theta` are rescaled to [0, 1] between the
    worst and the best row (0 for every row when all are equal).
    """
    _, w, U = normalised_utilities(particles, weights, F, top)
    return U @ w


def normalised_utilities(
    particles: Particles, weights: ArrayLike, F: ArrayLike, top: int = TOP
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return `(thetas, w, U)`: the `top` heaviest particles (P', d), their renormalised weights
    (P',) and each row's utility under each of them rescaled to [0, 1] among the rows of `F`,
    `U` (m, P') (0 for every row when all are equal): what `expected_scores` averages."""
    F = as_finite(F, "F", "(m, d)", ndim=2)
    if F.shape[0] == 0:
        raise ValueError("F must have at least one row, got shape (0, d)")
    thetas, w = _top(particles, np.asarray(weights, dtype=float), top)
    V = F @ thetas.T  # (m, P')
    lo, span = V.min(axis=0), V.max(axis=0) - V.min(axis=0)
    return thetas, w, np.divide(V - lo, span, out=np.zeros_like(V), where=span > 0)


def recommend_expected(particles: Particles, weights: ArrayLike, F: ArrayLike, top: int = TOP) -> int:
    """Return the row of `F` (m, d) with the highest `expected_scores` (ties: the first)."""
    return int(np.argmax(expected_scores(particles, weights, F, top)))


def weighted_quantiles(values: ArrayLike, weights: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Return the (len(q), d) weighted quantiles of each column of `values` (P, d), weights (P,).

    The quantile `q` of a column is its smallest value whose cumulative weight reaches `q` of
    the total (the inverse of the weighted distribution function, no interpolation).

    >>> weighted_quantiles([[1.0], [2.0], [3.0]], [0.2, 0.3, 0.5], [0.1, 0.5, 0.51])
    array([[1.],
           [2.],
           [3.]])
    """
    V = as_finite(values, "values", "(P, d)", ndim=2)
    return _sorted_quantiles(V, np.argsort(V, axis=0, kind="stable"), weights, q)


def _sorted_quantiles(V: np.ndarray, order: np.ndarray, weights: ArrayLike, q: ArrayLike) -> np.ndarray:
    """`weighted_quantiles` of `V` (P, d) given `order`, its columns' stable argsort (P, d)."""
    w = as_finite(weights, "weights", "(P,)", ndim=1)
    qs = as_finite(q, "q", "(k,)", ndim=1)
    if len(w) != len(V) or len(V) == 0:
        raise ValueError(
            f"need values (P, d) with P >= 1 and P weights, got values {V.shape} and {len(w)} weights"
        )
    if (w < 0).any() or w.sum() <= 0:
        raise ValueError("weights must be non-negative with a positive sum")
    if ((qs < 0) | (qs > 1)).any():
        raise ValueError(f"quantile levels q must lie in [0, 1], got {qs.tolist()}")
    cum = np.cumsum(w[order], axis=0)  # (P, d)
    out = np.empty((len(qs), V.shape[1]))
    for j in range(V.shape[1]):
        rows = np.searchsorted(cum[:, j], qs * cum[-1, j], side="left")
        out[:, j] = V[order[np.minimum(rows, len(V) - 1), j], j]
    return out


@lru_cache(maxsize=8)
def _direction_order(particles: Particles) -> np.ndarray:
    """The stable argsort (P, d) of each column of `particles.directions` (fixed for a run's particles)."""
    return np.argsort(particles.directions, axis=0, kind="stable")


def share_quantiles(particles: Particles, weights: ArrayLike, q: ArrayLike = (0.1, 0.5, 0.9)) -> np.ndarray:
    """Return the (len(q), d) posterior quantiles of each feature's share of weight, `theta_j / |theta|_1`.

    Over every particle with its posterior weight; the share of a particle is its direction
    (scales are positive, directions on the simplex). Equals
    `weighted_quantiles(particles.directions, weights, q)`, with the sort cached per `particles`.
    """
    return _sorted_quantiles(particles.directions, _direction_order(particles), weights, q)


def recommendation_confidence(
    particles: Particles, weights: ArrayLike, F: ArrayLike, index: int, tol: float = 0.02, top: int = TOP
) -> float:
    """Return the posterior probability that row `index` of `F` (m, d) is within `tol` of the best row.

    Scores are normalised per particle as in `expected_scores` (0 = worst row, 1 = best), over the
    same `top` heaviest particles; when all rows score alike every row counts as within `tol`.
    """
    F = as_finite(F, "F", "(m, d)", ndim=2)
    if not 0 <= index < len(F):
        raise ValueError(f"index must be a row of F (0..{len(F) - 1}), got {index}")
    if not tol >= 0:
        raise ValueError(f"tol must be a non-negative score difference, got {tol}")
    thetas, w = _top(particles, np.asarray(weights, dtype=float), top)
    V = F @ thetas.T  # (m, P')
    lo, span = V.min(axis=0), V.max(axis=0) - V.min(axis=0)
    U = np.divide(V - lo, span, out=np.zeros_like(V), where=span > 0)
    return float(w @ (U[index] >= U.max(axis=0) - tol))
