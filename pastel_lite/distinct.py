"""Pairs a person can tell apart: trees that act alike are one candidate, and no pair comes twice.

A person judges a pair by what the two trees do. Two trees that choose the same action on all
but a sliver of the states a person would see (say thresholds 44 and 44.01) look the same, so
they are one candidate and the simplest of them stands for it (fewest leaves, then shallowest,
then the earliest candidate). The states a person would see are `person_states(dataset.obs)`:
every k-th state of the oracle data the population was grown from (2,000 of the 20,000 that the
shipped populations hold; the VIPER runs visit them, so they are where sensible policies go), a
fixed and cheap set, the same in every run. `Behaviour` keeps each tree's actions on them.

A pair is eligible when its trees stand for two different candidates (their actions differ on at
least `MIN_SHARE` of the states), some feature differs by more than `MIN_GAP`, and no pair asked
before joins the same two candidates (a tree joins every representative it acts alike with).
"""

from __future__ import annotations

import threading
from collections.abc import Collection, Sequence

import numpy as np
from numpy.typing import ArrayLike

from pastel_lite.trees import Tree, compile_trees, depth, n_leaves

MIN_SHARE = 0.005
"""Trees whose actions differ on fewer than this share of the states are one candidate."""
MIN_GAP = 0.01
"""A pair whose features all differ by at most this is never asked (no feature tells them apart)."""
N_STATES = 2000
"""At most this many states in `person_states`."""


def person_states(obs: ArrayLike, n: int = N_STATES) -> np.ndarray:
    """Return every `ceil(len(obs) / n)`-th row of `obs` (s, obs_dim): at most `n` states, in order."""
    obs = np.asarray(obs, dtype=float)
    if obs.ndim != 2 or len(obs) == 0:
        raise ValueError(f"obs must have shape (s, obs_dim) with s >= 1 states, got {obs.shape}")
    if n < 1:
        raise ValueError(f"n must be at least 1 state, got {n}")
    return obs[:: -(-len(obs) // n)]


class Behaviour:
    """Each tree's actions on fixed `states` (s, obs_dim), computed once per tree and cached.

    Actions are in `0..n_actions-1`. Thread-safe: a labelling session steps on a second thread.
    """

    def __init__(self, states: ArrayLike, n_actions: int) -> None:
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or len(states) == 0:
            raise ValueError(f"states must have shape (s, obs_dim) with s >= 1, got {states.shape}")
        if n_actions < 1:
            raise ValueError(f"n_actions must be at least 1, got {n_actions}")
        self.states, self.n_actions = states, int(n_actions)
        self._actions: dict[Tree, np.ndarray] = {}
        self._one_hot: dict[Tree, np.ndarray] = {}  # (s * n_actions,) float32, for `disagreement`
        self._lock = threading.Lock()

    def __repr__(self) -> str:
        return f"Behaviour({len(self.states)} states, {len(self._actions)} trees cached)"

    def actions(self, trees: Sequence[Tree]) -> np.ndarray:
        """Return the (m, s) actions of `trees` on the states, acting only with the uncached ones."""
        return self._rows(trees, self._actions, np.int8)

    def disagreement(self, trees_a: Sequence[Tree], trees_b: Sequence[Tree]) -> np.ndarray:
        """Return the (m_a, m_b) share of the states on which `trees_a[i]` and `trees_b[k]` differ."""
        hot_a, hot_b = (self._rows(t, self._one_hot, np.float32) for t in (trees_a, trees_b))
        agree = hot_a @ hot_b.T
        return 1.0 - agree.astype(float) / len(self.states)  # agree: whole counts up to s, exact in float32

    def _rows(self, trees: Sequence[Tree], cache: dict[Tree, np.ndarray], dtype: type) -> np.ndarray:
        with self._lock:
            new = list(dict.fromkeys(t for t in trees if t not in self._actions))
            if new:
                s = len(self.states)
                rows = np.repeat(np.arange(len(new)), s)
                acted = compile_trees(new).act(rows, np.tile(self.states, (len(new), 1))).reshape(len(new), s)
                if acted.size and not 0 <= acted.min() <= acted.max() < self.n_actions:
                    raise ValueError(f"a tree chose an action outside 0..{self.n_actions - 1}")
                one_hot = (acted[:, :, None] == np.arange(self.n_actions)).reshape(len(new), -1)
                for tree, row, hot in zip(new, acted.astype(np.int8), one_hot.astype(np.float32)):
                    row.flags.writeable = hot.flags.writeable = False
                    self._actions[tree], self._one_hot[tree] = row, hot
            width = len(self.states) * (1 if cache is self._actions else self.n_actions)
            return np.array([cache[t] for t in trees], dtype=dtype).reshape(len(trees), width)


def simplest_first(trees: Sequence[Tree], order: ArrayLike | None = None) -> np.ndarray:
    """Return the positions of `trees` sorted by (leaves, depth, `order`); `order` defaults to position."""
    order = np.arange(len(trees)) if order is None else np.asarray(order)
    keys = [(n_leaves(t), depth(t), int(o)) for t, o in zip(trees, order)]
    return np.array(sorted(range(len(trees)), key=keys.__getitem__), dtype=int)


def representatives(
    behaviour: Behaviour, trees: Sequence[Tree], order: ArrayLike | None = None
) -> np.ndarray:
    """Return (m,) positions: `out[j]` is the tree of `trees` that stands for tree `j`.

    Greedy, simplest first (`simplest_first(trees, order)`): a tree whose actions differ from an
    earlier representative's on under `MIN_SHARE` of the states joins the first such one, else it
    becomes a representative (so representatives differ pairwise on at least `MIN_SHARE`).
    """
    out = np.arange(len(trees))
    if len(trees) < 2:
        return out
    D = behaviour.disagreement(trees, trees)
    reps: list[int] = []
    for j in simplest_first(trees, order):
        alike = [r for r in reps if D[j, r] < MIN_SHARE]
        if alike:
            out[j] = alike[0]
        else:
            reps.append(int(j))
    return out


def eligible_pairs(
    behaviour: Behaviour,
    candidates: Sequence[Tree],
    F: ArrayLike,
    rows: ArrayLike,
    asked: Collection[Collection[int]] = (),
) -> np.ndarray:
    """Return the (P, 2) candidate-index pairs `(i, k)`, i < k, that may be asked among `rows`.

    `rows` are candidate indices (e.g. the Pareto front) of `candidates` with features `F` (m, d);
    the pairs join two representatives of `rows` (`representatives`, earlier candidate first on a
    tie), some feature of theirs differs by more than `MIN_GAP`, and no pair in `asked` (candidate
    indices) has one tree acting alike with each of them. Lexicographic order.
    """
    F = np.asarray(F, dtype=float)
    rows = np.asarray(rows, dtype=int)
    if F.ndim != 2 or len(F) != len(candidates):
        raise ValueError(f"F must have one row per candidate ({len(candidates)}, d), got shape {F.shape}")
    if len(rows) and not (0 <= rows.min() and rows.max() < len(candidates)):
        raise ValueError(f"rows must be candidate indices in 0..{len(candidates) - 1}, got {rows.tolist()}")
    rows = np.unique(rows)
    reps = np.unique(rows[representatives(behaviour, [candidates[i] for i in rows], rows)])
    i, k = np.triu_indices(len(reps), k=1)
    ok = np.abs(F[reps[i]] - F[reps[k]]).max(axis=1, initial=0.0) > MIN_GAP
    pairs = [tuple(int(c) for c in pair) for pair in asked]
    if pairs and ok.any():
        trees = sorted({c for pair in pairs for c in pair})
        if any(len(p) != 2 or not 0 <= min(p) <= max(p) < len(candidates) for p in pairs):
            raise ValueError(f"asked pairs must hold two candidate indices in 0..{len(candidates) - 1}")
        at = {c: j for j, c in enumerate(trees)}
        D = behaviour.disagreement([candidates[c] for c in trees], [candidates[r] for r in reps])
        alike = D < MIN_SHARE
        done = np.zeros((len(reps), len(reps)), dtype=bool)
        for x, y in pairs:
            done |= np.outer(alike[at[x]], alike[at[y]])
        ok &= ~(done | done.T)[i, k]
    return np.stack([reps[i][ok], reps[k][ok]], axis=1).reshape(-1, 2)


def indistinguishable(
    behaviour: Behaviour, tree_a: Tree, tree_b: Tree, f_a: ArrayLike, f_b: ArrayLike
) -> bool:
    """Return whether a person cannot tell the pair apart: acts alike, or all features within `MIN_GAP`."""
    gap = np.max(np.abs(np.asarray(f_a, dtype=float) - np.asarray(f_b, dtype=float)))
    return bool(behaviour.disagreement([tree_a], [tree_b])[0, 0] < MIN_SHARE or gap <= MIN_GAP)
