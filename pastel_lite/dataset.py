"""Oracle-labelled states (`Dataset`) and the weighted CART fit to them (`fit_tree`).

Both VIPER (which builds the data) and the EA's subtree operators (which refit parts of a tree
to it) take them from here.
"""

from __future__ import annotations

import numbers
import threading
from dataclasses import dataclass

import numpy as np
import sklearn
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
    with sklearn.config_context(skip_parameter_validation=True):
        clf = DecisionTreeClassifier(max_depth=int(max_depth), random_state=state)
        return from_sklearn(clf.fit(X, dataset.actions, sample_weight=weights, check_input=False))


_RANDOM = threading.local()
"""Each thread's RandomState for `fit_tree` (re-seeded for every fit)."""
