"""The PASTEL loop (paper §4; docs/DESIGN.md, "The method: PASTEL's loop"): propose, ask, update, evolve.

A run is `init_state` then, T times, `propose` -> ask the user -> `step`, then `recommend_tree`.
Every function is pure given the state: all randomness comes from streams keyed by the run's
`seed`, a purpose and the query number `t` (`seeding.stream(seed, purpose, t)`, the purposes
named in `seeding.py`), so calling `propose` or
`recommend_tree` twice, or replaying answers from a log, gives the same run. Only the
`Evaluator`'s feature cache is shared between states; features are deterministic per tree.
"""

from __future__ import annotations

import dataclasses
import numbers
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from pastel_lite import seeding
from pastel_lite.distinct import Behaviour, eligible_pairs, person_states
from pastel_lite.envs import CARTPOLE, POTHOLE, env_info
from pastel_lite.estimates import (
    ANSWERS,
    diff_scores,
    fit_estimates,
    init_estimates,
    recommend,
    select_pair,
    update,
)
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.evolve import EAPopulation, EvolveConfig, generation, init_populations
from pastel_lite.pareto import pareto_front
from pastel_lite.posterior import (
    Particles,
    answer_information,
    draw_particles,
    log_likelihood,
    normalise,
    recommend_expected,
    select_pair_information,
)
from pastel_lite.trees import Tree

if TYPE_CHECKING:
    from pastel_lite.population import Population

PAPER_QUERIES = {POTHOLE: 40, CARTPOLE: 20}
"""The paper's query budget T per env."""
GENERATIONS_PER_QUERY = {POTHOLE: 1, CARTPOLE: 2}
"""EA generations after each query in the default EA: 40 per run at the paper's budget on both envs."""


class User(Protocol):
    """Anything that answers a query: 1 if it prefers `a`, 0 if `b`, 0.5 for "about the same"."""

    def answer(self, f_a: np.ndarray, f_b: np.ndarray) -> float:
        """Return 1, 0 or 0.5 for the trees with features `f_a`, `f_b` (each (d,))."""
        ...


@dataclass(frozen=True)
class PastelConfig:
    """Hyperparameters of a PASTEL run; ablations are `dataclasses.replace(config, flag=...)`."""

    n_estimates: int = 8
    """N, preference estimates in the ensemble (one EA each)."""
    n_queries: int | None = None
    """T, queries per run; None takes the paper's budget (40 PotholeWorld, 20 CartPole)."""
    alpha: float = 1.0
    """Learning rate of the Eq. 8 update (`estimator="sgd"`). Tuned over 0.25-4 (35 thetas, 1 seed):
    1 is best on CartPole (0.91 vs 0.89 at 0.5, 0.85 at 4), within noise of the best on PotholeWorld."""
    eta: float = 1.0
    """Step of the hypothetical updates that score a pair in Eq. 7 (0.1-10 tried: no clear effect)."""
    evolve: EvolveConfig | None = None
    """EA settings; `evolve.generations` run after each query. None is docs/DESIGN.md's
    EA (K = 16, elitism 4, ...) with `GENERATIONS_PER_QUERY[env_id]` generations: 2 on CartPole-v1,
    1 on PotholeWorld-v0, so a run gets 40 on both (`ea(env_id)`). One on CartPole left its best
    front tree at 0.984 and its score at 0.974 (docs/DECISIONS.md, "EA generations per query")."""
    adaptive: AdaptiveConfig | None = field(default_factory=AdaptiveConfig)
    """Adaptive evaluation of new trees (paper Eq. 9-10); None rolls out 32 episodes per tree."""
    use_ea: bool = True
    """False is PASTEL-DTEA: no EA, the candidates stay the initial population."""
    iterative: bool = True
    """False is PASTEL-ITER: one EA pass on the initial estimates before the first query, none after."""
    pareto: bool = True
    """False is PASTEL-PFF: no Pareto filtering; pairs and the recommendation range over all candidates."""
    selection: str = "information"
    """How the next pair is chosen from the front. "information": the pair whose answer is most
    informative about theta under the particle posterior (`posterior.select_pair_information`);
    "cosine": the paper's Eq. 7 on the estimates; "random" (PASTEL-CSS): a fresh pair uniformly.
    Default "information": see docs/DECISIONS.md "Asking and recommending with a posterior"."""
    recommendation: str = "expected"
    """How the tree to recommend is chosen from the front. "expected": the highest posterior mean
    of the normalised utility (`posterior.expected_scores`); "vote": the paper's vote, the tree most
    estimates rank first."""
    particles: int = 32768
    """Particles of the posterior that "information" and "expected" use (unused otherwise). 4,096
    were too coarse on PotholeWorld's 40 answers (0.984 vs 0.996, 35 theta, seed 0)."""
    estimator: str = "anchored"
    """How an answer changes the estimates. "sgd" is the paper's Eq. 8, one gradient step per
    answer; "anchored" refits every estimate on all answers so far, with a Gaussian prior of
    scale `prior_scale` centred on its own initial draw (`estimates.fit_estimates`). Default
    "anchored": see docs/DECISIONS.md "Preference estimates in the loop" for the measurements."""
    prior_scale: float = 3.0
    """Standard deviation of the anchored estimator's prior (unused by "sgd")."""
    nonnegative: bool = True
    """Keep the estimates in theta >= 0: the features are oriented larger-is-better, so every true
    preference is non-negative (the Pareto filter already assumes it). Initial draws become
    `|U(-r, r)|`; "sgd" clips after each step, "anchored" fits under the bound. False is the
    paper's unconstrained estimates."""
    distinct: bool = True
    """Ask only pairs a person can tell apart (`pastel_lite.distinct`): trees that act alike on the
    oracle data's states are one candidate, the simplest standing for them in pairs; no two
    candidates are compared twice, nor two whose features all lie within 0.01. The
    recommendation is unchanged. False is the pair choice of logs written before the field
    (they replay with False)."""

    def __post_init__(self) -> None:
        if self.selection not in ("information", "cosine", "random"):
            raise ValueError(
                f'selection must be "information", "cosine" (the paper\'s Eq. 7) or "random", '
                f"got {self.selection!r}"
            )
        if self.recommendation not in ("expected", "vote"):
            raise ValueError(
                f'recommendation must be "expected" or "vote" (the paper\'s), got {self.recommendation!r}'
            )
        if self.particles < 1:
            raise ValueError(f"particles must be at least 1, got {self.particles}")
        if self.estimator not in ("anchored", "sgd"):
            raise ValueError(
                f'estimator must be "anchored" or "sgd" (the paper\'s Eq. 8), got {self.estimator!r}'
            )
        if not self.prior_scale > 0:
            raise ValueError(f"prior_scale must be > 0, got {self.prior_scale}")
        if self.n_estimates < 1 or (self.n_queries is not None and self.n_queries < 0):
            raise ValueError(
                f"need n_estimates >= 1 and n_queries >= 0 (or None), got "
                f"{self.n_estimates} and {self.n_queries}"
            )
        if not (self.alpha > 0 and self.eta > 0):
            raise ValueError(f"alpha and eta must be > 0, got alpha={self.alpha}, eta={self.eta}")

    @property
    def uses_posterior(self) -> bool:
        """Whether pair choice or recommendation needs the particle posterior."""
        return self.selection == "information" or self.recommendation == "expected"

    @classmethod
    def quick(cls) -> PastelConfig:
        """A small preset for tests, CI and quick notebooks (smaller EAs, fewer episodes and particles)."""
        return cls(
            evolve=dataclasses.replace(EvolveConfig.quick(), generations=1),
            adaptive=AdaptiveConfig(n_min=4, rho=8),
            particles=4096,
        )

    def ea(self, env_id: str) -> EvolveConfig:
        """Return the EA settings for `env_id`: `evolve`, or the default EA with the env's generations."""
        env_info(env_id)
        return (
            self.evolve
            if self.evolve is not None
            else EvolveConfig(generations=GENERATIONS_PER_QUERY[env_id])
        )

    def queries(self, env_id: str) -> int:
        """Return T for `env_id`: `n_queries`, or the paper's budget when it is None."""
        env_info(env_id)
        return PAPER_QUERIES[env_id] if self.n_queries is None else self.n_queries


@dataclass(frozen=True)
class QueryRecord:
    """What happened at query `t` (1-based): the pair, the answer, and the state after it."""

    t: int
    pair: tuple[int, int]
    """Candidate indices (a, b) shown; `answer` 1 means a was preferred."""
    answer: float
    estimates: np.ndarray
    """(N, d) estimates after the update."""
    n_candidates: int
    front_size: int
    new_trees: int
    """Trees the EAs added to the candidates at this query."""
    recommendation: int
    """Candidate index the estimates vote for after this query."""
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
    """|Π0|: candidates `0..n_initial-1` are the initial population."""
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


def initial_estimates(config: PastelConfig, d: int, seed: int) -> np.ndarray:
    """Return the run's (N, d) estimates before any answer (also the anchored estimator's anchors)."""
    estimates = init_estimates(config.n_estimates, d, seeding.stream(seed, seeding.ESTIMATES, 0))
    return np.abs(estimates) if config.nonnegative else estimates


def weights(state: PastelState) -> np.ndarray:
    """Return the (P,) posterior weights of `state.particles` given every answer so far."""
    if state.log_weights is None:
        raise ValueError(
            "this run keeps no particle posterior: its config uses neither "
            'selection="information" nor recommendation="expected"'
        )
    return normalise(state.log_weights)


def _updated_estimates(state: PastelState, a: int, b: int, o: float) -> np.ndarray:
    """The estimates after answer `o` on candidates (a, b), by `state.config.estimator`."""
    config = state.config
    if config.estimator == "sgd":
        estimates = update(state.estimates, state.F[a], state.F[b], o, config.alpha)
        return np.maximum(estimates, 0.0) if config.nonnegative else estimates
    pairs = np.array([r.pair for r in state.history] + [(a, b)])
    answers = np.array([r.answer for r in state.history] + [o])
    diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
    anchors = initial_estimates(config, state.F.shape[1], state.seed)
    return fit_estimates(anchors, diffs, answers, config.prior_scale, config.nonnegative)


def _evolve(
    state: PastelState, thetas: np.ndarray, rng: np.random.Generator
) -> tuple[list[EAPopulation], list[Tree]]:
    populations, best, ea = list(state.populations), [], state.config.ea(state.env_id)
    for _ in range(ea.generations):
        populations, best = generation(thetas, populations, state.evaluator, state.dataset, rng, ea)
    return populations, best


def _with_trees(state: PastelState, trees: Sequence[Tree]) -> tuple[tuple[Tree, ...], np.ndarray, int]:
    """The candidates and features after adding the `trees` not yet among them."""
    known = set(state.candidates)
    new = [t for t in dict.fromkeys(trees) if t not in known]
    if not new:
        return state.candidates, state.F, 0
    return state.candidates + tuple(new), np.vstack([state.F, state.evaluator.features(new)]), len(new)


def init_state(
    env_id: str,
    config: PastelConfig | None = None,
    seed: int = 0,
    population: Population | None = None,
    evaluator: Evaluator | None = None,
) -> PastelState:
    """Return the state before the first query: Xavier estimates, Π0 as candidates, seeded EAs.

    `population` defaults to the shipped `load_population(env_id)`; `evaluator` (a cache that
    may be shared by runs with the same `config.adaptive`) defaults to a fresh one.
    """
    config = config or PastelConfig()
    if population is None:
        from pastel_lite.population import load_population

        population = load_population(env_id)
    if population.env_id != env_id:
        raise ValueError(f"population is for {population.env_id}, not {env_id}")
    evaluator = evaluator or Evaluator(env_id, adaptive=config.adaptive)
    if evaluator.env_id != env_id or evaluator.adaptive != config.adaptive:
        raise ValueError("evaluator must be for the same env and use config.adaptive")
    candidates = tuple(dict.fromkeys(population.trees))
    if len(candidates) < 2:
        raise ValueError(f"the initial population needs at least 2 distinct trees, got {len(candidates)}")
    F = evaluator.features(candidates)
    estimates = initial_estimates(config, F.shape[1], seed)
    populations = (
        init_populations(estimates, candidates, F, config.ea(env_id).population) if config.use_ea else []
    )
    particles = (
        draw_particles(config.particles, F.shape[1], seeding.stream(seed, seeding.PARTICLES, 0))
        if config.uses_posterior
        else None
    )
    behaviour = (
        Behaviour(person_states(population.dataset.obs), env_info(env_id).n_actions)
        if config.distinct
        else None
    )
    state = PastelState(
        env_id,
        config,
        seed,
        0,
        estimates,
        candidates,
        F,
        pareto_front(F),
        tuple(populations),
        frozenset(),
        (),
        len(candidates),
        evaluator,
        population.dataset,
        particles,
        None if particles is None else np.zeros(len(particles)),
        behaviour,
    )
    if config.use_ea and not config.iterative:  # PASTEL-ITER: the only EA pass, before any query
        populations, best = _evolve(state, estimates, seeding.stream(seed, seeding.ITER_PASS, 0))
        candidates, F, _ = _with_trees(state, best)
        state = dataclasses.replace(
            state, candidates=candidates, F=F, front=pareto_front(F), populations=tuple(populations)
        )
    return state


def propose(state: PastelState) -> tuple[int, int]:
    """Return the candidate indices `(a, b)` of the next query.

    The pool is the Pareto front (all candidates if `pareto=False`, or if the front is a single
    tree). `selection="information"` maximises the answer's information about theta and
    `"cosine"` minimises Eq. 7, both preferring pairs not asked yet; `"random"` draws a fresh
    pair uniformly (any pair once all were asked).

    With `config.distinct` the choice runs over the pool's eligible pairs
    (`distinct.eligible_pairs`: trees a person can tell apart, candidates not compared before);
    when the pool has none, over all candidates' eligible pairs that hold a pool tree, else over
    all of them; only when those are exhausted too, the choice above (the least-bad pair: fresh
    if one is left).
    """
    m = len(state.candidates)
    pool = state.front if state.config.pareto and len(state.front) >= 2 else np.arange(m)
    if state.config.distinct:
        pairs = eligible_pairs(state.behaviour, state.candidates, state.F, pool, state.asked)
        if not len(pairs) and len(pool) < m:
            everyone = eligible_pairs(state.behaviour, state.candidates, state.F, np.arange(m), state.asked)
            near = everyone[np.isin(everyone, pool).any(axis=1)]  # a front tree against any other
            pairs = near if len(near) else everyone
        if len(pairs):
            a, b = pairs[int(np.argmin(_pair_scores(state, pairs)))]
            return int(a), int(b)
    local = {int(c): j for j, c in enumerate(pool)}
    asked = [tuple(local[c] for c in pair) for pair in state.asked if all(c in local for c in pair)]
    if state.config.selection == "information":
        i, k = select_pair_information(state.particles, weights(state), state.F[pool], asked)
    elif state.config.selection == "cosine":
        i, k = select_pair(state.estimates, state.F[pool], state.config.eta, asked)
    else:
        pairs = np.stack(np.triu_indices(len(pool), k=1), axis=1)
        done = {tuple(sorted(p)) for p in asked}
        fresh = [j for j, (a, b) in enumerate(pairs) if (a, b) not in done] or range(len(pairs))
        i, k = pairs[int(seeding.stream(state.seed, seeding.RANDOM_PAIR, state.t).choice(fresh))]
    return int(pool[i]), int(pool[k])


def _pair_scores(state: PastelState, pairs: np.ndarray) -> np.ndarray:
    """The (P,) selection scores of candidate pairs `pairs` (P, 2), lower asked first (ties: the first)."""
    if state.config.selection == "information":
        diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
        return -answer_information(state.particles, weights(state), diffs)
    if state.config.selection == "cosine":
        return diff_scores(state.estimates, state.F, pairs, state.config.eta)
    # random selection: the argmin of uniform draws is a uniform pick among the pairs
    return seeding.stream(state.seed, seeding.RANDOM_PAIR, state.t).random(len(pairs))


def check_answer(o: object) -> float:
    """Return the answer `o` as a float, or raise `ValueError` unless it is 0, 0.5 or 1."""
    value = float(o) if isinstance(o, numbers.Real) else float("nan")
    if value not in ANSWERS:
        raise ValueError(
            f"an answer must be 1 (first tree preferred), 0 (second tree preferred) or "
            f"0.5 (about the same), got {o!r}"
        )
    return value


def step(state: PastelState, pair: tuple[int, int], o: float) -> PastelState:
    """Return the state after answer `o` on candidates `pair = (a, b)`: update, then evolve.

    All N estimates learn from the answer (`config.estimator`: the Eq. 8 step, or a refit on
    every answer so far), and so does the particle posterior if the run keeps one; with `use_ea`
    and `iterative`, the N EAs then run
    `config.ea(env_id).generations` generations on the updated estimates and each EA's best tree
    joins the candidates if it is new.
    """
    o = check_answer(o)
    a, b = (int(c) for c in pair)
    m = len(state.candidates)
    if a == b or not (0 <= a < m and 0 <= b < m):
        raise ValueError(f"pair must hold two different candidate indices in 0..{m - 1}, got {pair}")
    start = time.perf_counter()
    estimates = _updated_estimates(state, a, b, o)
    log_weights = state.log_weights
    if state.particles is not None:
        log_weights = log_weights + log_likelihood(state.particles, (state.F[a] - state.F[b])[None], [o])
    state = dataclasses.replace(
        state,
        estimates=estimates,
        t=state.t + 1,
        log_weights=log_weights,
        asked=state.asked | {frozenset((a, b))},
    )
    added = 0
    if state.config.use_ea and state.config.iterative:
        populations, best = _evolve(state, estimates, seeding.stream(state.seed, seeding.EVOLVE, state.t))
        candidates, F, added = _with_trees(state, best)
        state = dataclasses.replace(
            state, candidates=candidates, F=F, front=pareto_front(F), populations=tuple(populations)
        )
    index, _ = recommend_tree(state)
    record = QueryRecord(
        state.t,
        (a, b),
        o,
        estimates,
        len(state.candidates),
        len(state.front),
        added,
        index,
        time.perf_counter() - start,
    )
    return dataclasses.replace(state, history=state.history + (record,))


def recommend_tree(state: PastelState) -> tuple[int, Tree]:
    """Return `(index, tree)`: the front tree of highest expected score, or most votes.

    `recommendation="expected"`: the highest posterior mean of the normalised utility among the
    front. `"vote"`: the tree most estimates rank first (ties: the run's vote stream). Both run over
    the Pareto front (all candidates if `pareto=False`): a dominated tree is worse under every
    non-negative preference, but an estimate with a negative weight can rank it first; on
    PotholeWorld this raised the vote's mean score from 0.90 to 0.94 (7 thetas x 2 seeds).
    `config.distinct` does not change it: trees that act alike can still differ in their
    structural features (docs/DECISIONS.md, "Pairs a person can tell apart").
    """
    pool = state.front if state.config.pareto else np.arange(len(state.candidates))
    if state.config.recommendation == "expected":
        j = recommend_expected(state.particles, weights(state), state.F[pool])
    else:
        j = recommend(state.estimates, state.F[pool], seeding.stream(state.seed, seeding.VOTE, state.t))
    index = int(pool[j])
    return index, state.candidates[index]


def run_pastel(
    env_id: str,
    user: User,
    config: PastelConfig | None = None,
    seed: int = 0,
    population: Population | None = None,
    evaluator: Evaluator | None = None,
) -> PastelResult:
    """Run PASTEL for `config.queries(env_id)` queries answered by `user`; return the recommendation."""
    start = time.perf_counter()
    state = init_state(env_id, config, seed, population, evaluator)
    for _ in range(state.config.queries(env_id)):
        a, b = propose(state)
        state = step(state, (a, b), check_answer(user.answer(state.F[a], state.F[b])))
    index, tree = recommend_tree(state)
    return PastelResult(tree, index, state.F[index].copy(), state, time.perf_counter() - start)
