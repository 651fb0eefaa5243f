"""What a PASTEL run knows and records: the state between queries, one record per query, the result.

`PastelState` is what `pastel.step` maps to the next state; `QueryRecord` is what happened at one
query; `PastelResult` is what `pastel.run_pastel` returns. `User` is anything that answers
(`check_answer` checks what it says); `weights` reads the state's posterior.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pastel_lite.distinct import Behaviour
from pastel_lite.estimates import ANSWERS
from pastel_lite.evaluate import Evaluator
from pastel_lite.evolve import EAPopulation
from pastel_lite.pastel_config import PastelConfig
from pastel_lite.posterior import Particles, normalise
from pastel_lite.trees import Tree


class User(Protocol):
    """Anything that answers a query: 1 if it prefers `a`, 0 if `b`, 0.5 for "about the same".

    None skips the question (the loop moves on without learning). A user with a true attribute
    `wants_trees` is also given the two trees (`answer(f_a, f_b, trees=(tree_a, tree_b))`), for
    a taste the features do not capture (`users.HiddenFeatureUser`).
    """

    def answer(self, f_a: np.ndarray, f_b: np.ndarray) -> float | None:
        """Return 1, 0 or 0.5 for the trees with features `f_a`, `f_b` (each (d,)), or None to skip."""
        ...


def ask(user: User, F: np.ndarray, trees: Sequence[Tree], a: int, b: int) -> float | None:
    """Return `user`'s checked answer on candidates `a`, `b` (rows of `F`), or None for a skip."""
    if getattr(user, "wants_trees", False):
        o = user.answer(F[a], F[b], trees=(trees[a], trees[b]))  # type: ignore[call-arg]
    else:
        o = user.answer(F[a], F[b])
    return None if o is None else check_answer(o)


def check_answer(o: object) -> float:
    """Return the answer `o` as a float, or raise `ValueError` unless it is 0, 0.5 or 1."""
    value = float(o) if isinstance(o, numbers.Real) else float("nan")
    if value not in ANSWERS:
        raise ValueError(
            f"an answer must be 1 (first tree preferred), 0 (second tree preferred) or "
            f"0.5 (about the same), got {o!r}"
        )
    return value


@dataclass(frozen=True)
class QueryRecord:
    """What happened at query `t` (1-based): the pair, the answer, and the state after it."""

    t: int
    pair: tuple[int, int]
    """Candidate indices (a, b) shown; `answer` 1 means a was preferred."""
    answer: float
    """1, 0 or 0.5; NaN for a skipped question (nothing was learned from it)."""
    estimates: np.ndarray
    """(N, d) estimates after the update."""
    n_candidates: int
    front_size: int
    new_trees: int
    """Trees the EAs added to the candidates at this query."""
    recommendation: int
    """Candidate index `pastel.recommend_tree` gives after this query, by `config.recommendation`:
    "expected" (the default) the front tree of highest posterior expected score (or, while the
    satisficer model explains the answers better, its pick), "vote" the front tree most estimates
    rank first."""
    seconds: float
    """Time of `step` (update + EA), without the user's thinking time."""


@dataclass(frozen=True)
class PastelState:
    """Everything a PASTEL run knows after `t` queries. `F` (m, d) are the candidates' features."""

    env_id: str
    config: PastelConfig
    seed: int
    t: int
    estimates: np.ndarray
    candidates: tuple[Tree, ...]
    F: np.ndarray
    front: np.ndarray
    """(k,) candidate indices of the Pareto front of `F`."""
    populations: tuple[EAPopulation, ...]
    """One EA population per estimate; empty when `use_ea=False`."""
    asked: frozenset[frozenset[int]]
    history: tuple[QueryRecord, ...]
    n_initial: int
    """Candidates `0..n_initial-1` are the initial ones: Π0, then (`uses_library`) the library's others."""
    evaluator: Evaluator = field(repr=False)
    dataset: object = field(repr=False)
    """The oracle data (`viper.Dataset`) the EA's subtree operators fit to."""
    particles: Particles | None = field(default=None, repr=False)
    """The prior draws of the particle posterior (None when the config does not use it)."""
    log_weights: np.ndarray | None = field(default=None, repr=False)
    """(P,) log-likelihood of every answer so far under each particle (None without particles)."""
    behaviour: Behaviour | None = field(default=None, repr=False)
    """Each candidate's actions on the states a person would see (None unless `config.distinct`);
    a cache shared between states, like the evaluator's."""
    rule_log_weights: np.ndarray | None = field(default=None, repr=False)
    """(R,) log-likelihood of every answer so far under each satisficer of `satisficing.rules(d)`
    (None unless `config.uses_satisficers`)."""

    def __repr__(self) -> str:
        return (
            f"PastelState({self.env_id!r}, t={self.t}/{self.config.queries(self.env_id)}, "
            f"{len(self.candidates)} candidates ({self.n_initial} initial), front {len(self.front)})"
        )


@dataclass(frozen=True)
class PastelResult:
    """The outcome of `run_pastel`: the recommended tree, its run-time features, and the history."""

    tree: Tree
    index: int
    features: np.ndarray
    """(d,) features of `tree` as the run saw them (adaptive evaluation)."""
    state: PastelState
    seconds: float

    @property
    def history(self) -> tuple[QueryRecord, ...]:
        """One record per query."""
        return self.state.history


def weights(state: PastelState) -> np.ndarray:
    """Return the (P,) posterior weights of `state.particles` given every answer so far."""
    if state.log_weights is None:
        raise ValueError(
            "this run keeps no particle posterior: its config uses neither a posterior pair choice "
            '(selection="information" or "direction") nor recommendation="expected"'
        )
    return normalise(state.log_weights)
