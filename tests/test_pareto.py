"""Pareto front: brute-force agreement with ties and duplicates, speed, bad input."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from pastel_lite.pareto import dominates, pareto_front


def brute_force_front(F):
    """Rows no other row dominates, each distinct row once (its lowest index); all pairs at once."""
    F = np.asarray(F, dtype=float)
    y, x = F[None, :, :], F[:, None, :]  # [i, j] compares row j (y) against row i (x)
    dominated = (np.all(y >= x, axis=2) & np.any(y > x, axis=2)).any(axis=1)
    duplicate = np.tril(np.all(y == x, axis=2), k=-1).any(axis=1)
    return np.flatnonzero(~dominated & ~duplicate).tolist()


def test_brute_force_reference_itself():
    F = [[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.4, 0.5]]
    assert brute_force_front(F) == [0, 1, 3]


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 40).flatmap(
        lambda m: st.integers(1, 4).flatmap(
            lambda d: hnp.arrays(float, (m, d), elements=st.sampled_from([-0.0, 0.0, 0.25, 0.5, 1.0]))
        )
    )
)
def test_front_matches_brute_force_with_ties_and_duplicates(F):
    assert pareto_front(F).tolist() == brute_force_front(F)


@settings(max_examples=25, deadline=None)
@given(
    st.integers(257, 900), st.integers(2, 5), st.sampled_from([2, 4, 10, 10**6]), st.integers(0, 2**32 - 1)
)
def test_front_matches_brute_force_across_blocks(m, d, levels, seed):
    F = np.random.default_rng(seed).integers(0, levels, size=(m, d)) / levels
    assert pareto_front(F).tolist() == brute_force_front(F)


def test_front_members_are_mutually_non_dominated_and_cover_the_rest():
    F = np.random.default_rng(0).random((2000, 4))
    front = pareto_front(F)
    for i in front:
        assert not any(dominates(F[j], F[i]) for j in front)
    rest = np.setdiff1d(np.arange(len(F)), front)
    for i in rest[:200]:
        assert any(dominates(F[j], F[i]) for j in front)


def test_small_examples():
    assert pareto_front([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5], [0.4, 0.4]]).tolist() == [0, 1, 2]
    assert pareto_front([[0.3, 0.3], [0.3, 0.3]]).tolist() == [0]
    assert pareto_front(np.zeros((0, 4))).tolist() == []
    assert dominates([1.0, 0.5], [1.0, 0.4]) and not dominates([1.0, 0.5], [1.0, 0.5])
    assert not dominates([1.0, 0.0], [0.0, 1.0])


def test_ten_thousand_candidates():
    # Speed is measured in benchmarks/pareto.py; here: the answer on a large input is right.
    F = np.random.default_rng(1).random((10_000, 4))
    front = pareto_front(F)
    assert 50 < len(front) < 1000  # ~ (ln m)^(d-1) / (d-1)! for uniform points
    rest = np.setdiff1d(np.arange(len(F)), front)
    dominated = (
        (F[front][:, None] >= F[rest][None]).all(-1) & (F[front][:, None] > F[rest][None]).any(-1)
    ).any(0)
    assert dominated.all(), "every row off the front is dominated by a front row"
    on = F[front]
    assert not ((on[:, None] >= on[None]).all(-1) & (on[:, None] > on[None]).any(-1)).any()


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: pareto_front(np.ones(4)), r"F must have shape \(m, d\)"),
        (lambda: pareto_front([[0.0, np.nan]]), "F must be finite"),
        (lambda: dominates([1.0, 0.0], [1.0, 0.0, 0.0]), "same shape"),
    ],
)
def test_bad_input_is_explained(call, match):
    with pytest.raises(ValueError, match=match):
        call()
