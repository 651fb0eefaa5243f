"""Oracle-labelled states (`Dataset`) and the weighted CART fit to them (`fit_tree`).

Both VIPER (which builds the data) and the EA's subtree operators (which refit parts of a tree
to it) take them from here.
"""

from __future__ import annotations

import numbers
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sklearn
import sklearn.tree._classes as _sklearn_classes
from sklearn.tree import DecisionTreeClassifier

from pastel_lite.tree_formats import from_sklearn
from pastel_lite.trees import Tree


@dataclass(frozen=True, eq=False)
class Dataset:
    """Oracle-labelled states: `obs` `(n, obs_dim)`, `actions` `(n,)` int, `weights` `(n,)` >= 0."""

    obs: np.ndarray
    actions: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        obs, actions, weights = (np.asarray(a) for a in (self.obs, self.actions, self.weights))
        if obs.ndim != 2 or actions.shape != (len(obs),) or weights.shape != (len(obs),):
            raise ValueError(
                f"need obs (n, obs_dim), actions (n,) and weights (n,), got shapes "
                f"{obs.shape}, {actions.shape} and {weights.shape}"
            )
        if len(weights) and (not np.all(np.isfinite(weights)) or weights.min() < 0):
            raise ValueError("weights must be finite and non-negative")

    def __len__(self) -> int:
        return len(self.obs)

    def __repr__(self) -> str:
        w = np.asarray(self.weights)
        mean = f", mean weight {w.mean():.3g}" if len(w) else ""
        return f"Dataset({len(self)} states of dim {np.shape(self.obs)[1]}{mean})"

    def concat(self, other: Dataset) -> Dataset:
        """Return the rows of `self` followed by the rows of `other`."""
        return Dataset(
            np.concatenate([self.obs, other.obs]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.weights, other.weights]),
        )

    def subsample(self, size: int, rng: np.random.Generator) -> Dataset:
        """Return at most `size` rows drawn without replacement (kept in their original order)."""
        if len(self) <= size:
            return self
        keep = np.sort(rng.choice(len(self), size=size, replace=False))
        return Dataset(self.obs[keep], self.actions[keep], self.weights[keep])


def fit_tree(dataset: Dataset, max_depth: int, random_state: int) -> Tree:
    """Return the weighted CART tree of depth <= `max_depth` fit to the oracle's actions.

    The plain version it must equal (tests/test_generation_speed_equivalence.py) is sklearn's checked
    fit, `DecisionTreeClassifier(max_depth=max_depth, random_state=random_state).fit(dataset.obs,
    dataset.actions, sample_weight=weights)`, which unusual input still takes.
    """
    weights = np.asarray(dataset.weights, float)
    if weights.sum() <= 0:  # no state where the choice matters: every state counts the same
        weights = np.ones_like(weights)
    # sklearn's input check converts X to float32 and scans it for NaN / inf, its parameter check
    # inspects the estimator's signature, and `random_state=int` seeds a new RandomState from OS
    # entropy first (docs/DECISIONS.md, "Rollout speed"). Converting X here, skipping both checks
    # and re-seeding this thread's RandomState with `random_state` fits the same tree (the builder
    # sees the same float32 data and the same RandomState state). Data whose float32 sum is not
    # finite (NaN, inf, overflow) and unusual arguments take sklearn's checked path.
    # sklearn's label check (`check_classification_targets`, about a third of a small fit) is
    # skipped too for labels it surely accepts (`_plain_labels`, `_trusted_labels`), and so is its
    # sample-weight check for weights it surely returns unchanged (`_plain_weights`, `_trusted_weights`).
    X = np.asarray(dataset.obs, dtype=np.float32)
    plain = (
        isinstance(max_depth, numbers.Integral)
        and max_depth >= 1
        and isinstance(random_state, numbers.Integral)
    )
    if not (plain and np.isfinite(X.sum())):
        clf = DecisionTreeClassifier(max_depth=max_depth, random_state=random_state)
        return from_sklearn(clf.fit(dataset.obs, dataset.actions, sample_weight=weights))
    state = getattr(_RANDOM, "state", None)
    if state is None:
        state = _RANDOM.state = np.random.RandomState()
    state.seed(random_state)  # the state `np.random.RandomState(random_state)` starts in
    actions = np.asarray(dataset.actions)
    _TRUSTED.on = _plain_labels(actions)
    _TRUSTED.weights = weights if _plain_weights(weights) else None
    try:
        with sklearn.config_context(skip_parameter_validation=True):
            clf = DecisionTreeClassifier(max_depth=int(max_depth), random_state=state)
            return from_sklearn(clf.fit(X, actions, sample_weight=weights, check_input=False))
    finally:
        _TRUSTED.on, _TRUSTED.weights = False, None


_RANDOM = threading.local()
"""Each thread's RandomState for `fit_tree` (re-seeded for every fit)."""
_TRUSTED = threading.local()
"""Whether this thread's current `fit_tree` skips sklearn's label check (`_trusted_labels`), and
the weights whose check it skips (`_trusted_weights`; None: none)."""
_MAX_LABEL = 16
"""Labels a fast fit passes unchecked lie in 0.._MAX_LABEL - 1 (every env here has 2 or 3 actions)."""


def _plain_labels(actions: np.ndarray) -> bool:
    """Whether sklearn's label check surely accepts `actions` without a warning: integers in
    0.._MAX_LABEL - 1, at least 2 * _MAX_LABEL of them (so at most half of them are distinct)."""
    return (
        actions.dtype.kind in "iu"
        and len(actions) >= 2 * _MAX_LABEL
        and 0 <= actions.min()
        and actions.max() < _MAX_LABEL
    )


def _plain_weights(weights: np.ndarray) -> bool:
    """Whether sklearn's `_check_sample_weight(weights, X, dtype=np.float64)` surely returns `weights`
    itself: a C-contiguous float64 vector of finite, non-negative weights, not all zero."""
    return (
        type(weights) is np.ndarray
        and weights.dtype == np.float64
        and weights.ndim == 1
        and weights.flags.c_contiguous
        and len(weights) > 0
        and weights.min() >= 0
        and 0 < weights.sum() < np.inf
    )


def _trusted_weights(check: Callable[..., np.ndarray]) -> Callable[..., np.ndarray]:
    """Wrap sklearn's `_check_sample_weight` to return the weights of this thread's fast fit as they are.

    Those weights pass `_plain_weights`, for which the check returns the same array (it only
    converts, and raises on wrong shapes, non-finite or all-zero weights); the call must be the one
    `DecisionTreeClassifier.fit` makes (sklearn 1.9 passes `dtype=np.float64` by keyword), on the
    very array `fit_tree` passed, with one weight per row of `X`. Every other call, in any thread,
    runs the check as before, and so does every call of sklearn 1.4, which passes the dtype by
    position.
    """

    def checked(sample_weight: object, X: object, *args: object, **kwargs: object) -> np.ndarray:
        trusted = getattr(_TRUSTED, "weights", None)
        if (
            trusted is not None
            and sample_weight is trusted
            and not args
            and kwargs == {"dtype": np.float64}
            and len(trusted) == np.shape(X)[0]
        ):
            return trusted
        return check(sample_weight, X, *args, **kwargs)  # e.g. older sklearn: (w, X, DOUBLE)

    checked.__wrapped__ = check  # type: ignore[attr-defined]
    return checked


def _trusted_labels(check: Callable[[object], None]) -> Callable[[object], None]:
    """Wrap sklearn's `check_classification_targets` to pass the labels of this thread's fast fit.

    Those labels pass `_plain_labels`, which the check always accepts without a warning (it
    rejects non-integer labels and warns when more than half of 20+ labels are distinct); every
    other call, in any thread, runs the check as before.
    """

    def checked(y: object) -> None:
        if not getattr(_TRUSTED, "on", False):
            check(y)

    checked.__wrapped__ = check  # type: ignore[attr-defined]
    return checked


def _wrap_sklearn_check(name: str, wrap: Callable[[Callable], Callable]) -> None:
    """Replace sklearn's tree module's check `name` by `wrap(check)`, once (if sklearn has it)."""
    check = getattr(_sklearn_classes, name, None)
    if callable(check) and not hasattr(check, "__wrapped__"):
        setattr(_sklearn_classes, name, wrap(check))


_wrap_sklearn_check("check_classification_targets", _trusted_labels)
_wrap_sklearn_check("_check_sample_weight", _trusted_weights)
