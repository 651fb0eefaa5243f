"""`from_sklearn`: the tree policy of a fitted scikit-learn `DecisionTreeClassifier`."""

from __future__ import annotations

from typing import Any

import numpy as np

from pastel_lite.tree_values import Leaf, Split, Tree


def from_sklearn(clf: Any) -> Tree:
    """Return the tree policy of a fitted `sklearn.tree.DecisionTreeClassifier` with integer labels.

    Leaves take the class `clf.predict` would (argmax of the leaf's class weights, mapped
    through `clf.classes_`). sklearn compares `float32(x) <= threshold`, we compare `x` itself,
    so the two can differ only for `x` within float32 rounding of a threshold.
    """
    t = getattr(clf, "tree_", None)
    if t is None or not hasattr(clf, "classes_"):
        raise ValueError("expected a fitted sklearn DecisionTreeClassifier (call clf.fit first)")
    if t.n_outputs != 1:
        raise ValueError(f"expected a single-output classifier, got {t.n_outputs} outputs")
    classes = np.asarray(clf.classes_)
    if classes.dtype.kind not in "iuf" or not np.all(classes == np.round(classes)) or classes.min() < 0:
        raise ValueError(f"class labels must be non-negative integer actions, got {classes.tolist()}")

    # Each `tree_` attribute access builds a new array: read every node array once.
    left, right = t.children_left.tolist(), t.children_right.tolist()
    feature, threshold = t.feature.tolist(), t.threshold.tolist()
    action = [int(c) for c in classes[np.argmax(t.value[:, 0, :], axis=1)]]

    def build(i: int) -> Tree:
        if left[i] == right[i]:  # sklearn marks leaves with -1 for both
            return Leaf(action[i])
        return Split(feature[i], threshold[i], build(left[i]), build(right[i]))

    return build(0)
