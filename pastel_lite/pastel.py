"""The PASTEL loop (paper §4; docs/DESIGN.md, "The method: PASTEL's loop"): propose, ask, update, evolve.

A run is `init_state` then, T times, `propose` -> ask the user -> `step`, then `recommend_tree`.
Every function is pure given the state: all randomness comes from streams keyed by the run's
`seed`, a purpose and the query number `t` (`seeding.stream(seed, purpose, t)`, the purposes
named in `seeding.py`), so calling `propose` or `recommend_tree` twice, or replaying answers from
a log, gives the same run. Only the `Evaluator`'s feature cache is shared between states;
features are deterministic per tree.

Beside this module: `pastel_config` (`PastelConfig`), `pastel_state` (`PastelState`,
`QueryRecord`, `PastelResult`) and `selection` (how `propose` picks the pair); their names are
re-exported here.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from pastel_lite import seeding
from pastel_lite.distinct import Behaviour, person_states
from pastel_lite.envs import env_info
from pastel_lite.estimates import fit_estimates, init_estimates, recommend, update
from pastel_lite.evaluate import Evaluator
from pastel_lite.evolve import generation, init_populations
from pastel_lite.pareto import pareto_front
from pastel_lite.pastel_config import (  # the settings, re-exported for existing imports
    GENERATIONS_PER_QUERY as GENERATIONS_PER_QUERY,
    PAPER_QUERIES as PAPER_QUERIES,
    PastelConfig,
)
from pastel_lite.pastel_state import (  # the state and records, re-exported for existing imports
    PastelResult,
    PastelState,
    QueryRecord,
    User,
    ask,
    check_answer,
    weights,
)
from pastel_lite.posterior import draw_particles, log_likelihood, recommend_expected
from pastel_lite.satisficing import (
    log_likelihood as rule_log_likelihood,
    log_odds,
    recommend_satisficing,
    rules,
)
from pastel_lite.selection import PairRule, next_pair, pair_pool
from pastel_lite.trees import Tree

if TYPE_CHECKING:
    from pastel_lite.population import Population


def initial_estimates(config: PastelConfig, d: int, seed: int) -> np.ndarray:
    """Return the run's (N, d) estimates before any answer (also the anchored estimator's anchors)."""
    estimates = init_estimates(config.n_estimates, d, seeding.stream(seed, seeding.ESTIMATES, 0))
    return np.abs(estimates) if config.nonnegative else estimates


def _updated_estimates(state: PastelState, a: int, b: int, o: float) -> np.ndarray:
    """The estimates after answer `o` on candidates (a, b), by `state.config.estimator`."""
    config = state.config
    if config.estimator == "sgd":
        estimates = update(state.estimates, state.F[a], state.F[b], o, config.alpha)
        return np.maximum(estimates, 0.0) if config.nonnegative else estimates
    answered = [r for r in state.history if not np.isnan(r.answer)]  # a skipped query teaches nothing
    pairs = np.array([r.pair for r in answered] + [(a, b)])
    answers = np.array([r.answer for r in answered] + [o])
    diffs = state.F[pairs[:, 0]] - state.F[pairs[:, 1]]
    anchors = initial_estimates(config, state.F.shape[1], state.seed)
    counts = config.answer_counts([r.t for r in answered] + [state.t + 1], state.t + 1)
    return fit_estimates(anchors, diffs, answers, config.prior_scale, config.nonnegative, counts)


def _evolved(state: PastelState, thetas: np.ndarray, rng: np.random.Generator) -> tuple[PastelState, int]:
    """The state after one query's worth of EA generations on `thetas` (N, d), each EA's best tree
    joining the candidates if it is new; and how many joined."""
    populations, best, ea = list(state.populations), [], state.config.ea(state.env_id)
    for _ in range(ea.generations):
        populations, best = generation(thetas, populations, state.evaluator, state.dataset, rng, ea)
    candidates, F, added = _with_trees(state, best)
    state = dataclasses.replace(
        state, candidates=candidates, F=F, front=pareto_front(F), populations=tuple(populations)
    )
    return state, added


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
    """Return the state before the first query: Xavier estimates, Π0 (and the library) as candidates, EAs.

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
    if config.uses_library(env_id):  # Π0's trees first, then the library's others
        from pastel_lite.library import load_library

        candidates = tuple(dict.fromkeys(candidates + load_library(env_id)))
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
        np.zeros(len(rules(F.shape[1]))) if config.uses_satisficers else None,
    )
    if config.use_ea and not config.iterative:  # PASTEL-ITER: the only EA pass, before any query
        state, _ = _evolved(state, estimates, seeding.stream(seed, seeding.ITER_PASS, 0))
    return state


def propose(state: PastelState) -> tuple[int, int]:
    """Return the candidate indices `(a, b)` of the next query, by `config.selection`.

    Except when the satisficer model explains the answers better (`satisficer_odds` > 0) and its
    pick differs from the weighers' (`model_picks`) in a pair not asked yet: then that pair, so
    the person's own answer decides between the two recommendations.

    The rules and the tiers they share (Pareto front, pairs a person can tell apart with
    `config.distinct`, fresh pairs first) are `pastel_lite.selection`'s `next_pair`.
    """
    config = state.config
    if state.rule_log_weights is not None and satisficer_odds(state) > 0.0:
        weigher, satisficer = model_picks(state)
        if weigher != satisficer and frozenset((weigher, satisficer)) not in state.asked:
            return weigher, satisficer  # which of the two picks the person prefers
    rule = PairRule(
        config.selection,
        state.estimates,
        config.eta,
        state.particles,
        weights(state) if config.selection in ("information", "direction") else None,
        state.seed,
        state.t,
    )
    pool = pair_pool(state.front, len(state.candidates), config.pareto)
    behaviour = state.behaviour if config.distinct else None
    return next_pair(rule, state.F, pool, state.asked, behaviour, state.candidates)


def step(state: PastelState, pair: tuple[int, int], o: float | None) -> PastelState:
    """Return the state after answer `o` on candidates `pair = (a, b)`: update, then evolve.

    All N estimates learn from the answer (`config.estimator`: the Eq. 8 step, or a refit on
    every answer so far), and so does the particle posterior if the run keeps one; with `use_ea`
    and `iterative`, the N EAs then run
    `config.ea(env_id).generations` generations on the updated estimates and each EA's best tree
    joins the candidates if it is new. `o = None` is a skipped question: the query is spent and
    the pair counts as asked, but nothing is learned (its record's answer is NaN); the EAs still run.
    """
    o = None if o is None else check_answer(o)
    a, b = (int(c) for c in pair)
    m = len(state.candidates)
    if a == b or not (0 <= a < m and 0 <= b < m):
        raise ValueError(f"pair must hold two different candidate indices in 0..{m - 1}, got {pair}")
    start = time.perf_counter()
    estimates, log_weights, rule_weights = state.estimates, state.log_weights, state.rule_log_weights
    if o is not None:
        estimates = _updated_estimates(state, a, b, o)
    if state.particles is not None:
        if state.config.forget < 1.0:
            log_weights = state.config.forget * log_weights  # every earlier answer counts gamma times less
        if o is not None:
            log_weights = log_weights + log_likelihood(state.particles, (state.F[a] - state.F[b])[None], [o])
    if rule_weights is not None:
        if state.config.forget < 1.0:
            rule_weights = state.config.forget * rule_weights
        if o is not None:
            rule_weights = rule_weights + rule_log_likelihood(
                rules(state.F.shape[1]), state.F[a], state.F[b], o
            )
    state = dataclasses.replace(
        state,
        estimates=estimates,
        t=state.t + 1,
        log_weights=log_weights,
        rule_log_weights=rule_weights,
        asked=state.asked | {frozenset((a, b))},
    )
    added = 0
    if state.config.use_ea and state.config.iterative:
        state, added = _evolved(state, estimates, seeding.stream(state.seed, seeding.EVOLVE, state.t))
    index, _ = recommend_tree(state)
    record = QueryRecord(
        state.t,
        (a, b),
        float("nan") if o is None else o,
        estimates,
        len(state.candidates),
        len(state.front),
        added,
        index,
        time.perf_counter() - start,
    )
    return dataclasses.replace(state, history=state.history + (record,))


def satisficer_odds(state: PastelState) -> float:
    """Return the posterior log odds that the person is a satisficer, not a weigher (`satisficing.log_odds`).

    Raises `ValueError` when the run keeps no satisficer model (`config.satisficers` = 0 or the
    "vote" recommendation).
    """
    if state.rule_log_weights is None or state.log_weights is None:
        raise ValueError(
            "this run keeps no satisficer model: its config has satisficers=0 or recommends by vote"
        )
    return log_odds(state.rule_log_weights, state.log_weights, state.config.satisficers)


def recommend_tree(state: PastelState) -> tuple[int, Tree]:
    """Return `(index, tree)`: the front tree of highest expected score, or most votes.

    `recommendation="expected"`: the highest posterior mean of the normalised utility among the
    front; but when the run keeps a satisficer model and it explains the answers better than the
    weighers' posterior (`satisficer_odds` > 0), the front tree of highest expected share of the
    front its rule ranks below it (`satisficing.expected_shares`), unless the person was asked
    about it against the weighers' pick and did not prefer it. `"vote"`: the tree most
    estimates rank first (ties: the run's vote stream). All run over
    the Pareto front (all candidates if `pareto=False`): a dominated tree is worse under every
    non-negative preference, but an estimate with a negative weight can rank it first
    (docs/DECISIONS.md, "The PASTEL loop"). `config.distinct` does not change it: trees that act
    alike can still differ in their structural features (docs/DECISIONS.md, "Pairs a person can
    tell apart").
    """
    if state.config.recommendation == "vote":
        pool = recommendation_pool(state)
        index = int(
            pool[recommend(state.estimates, state.F[pool], seeding.stream(state.seed, seeding.VOTE, state.t))]
        )
    elif state.rule_log_weights is not None and satisficer_odds(state) > 0.0:
        weigher, satisficer = model_picks(state)
        said = _answer_on(state, satisficer, weigher)
        index = satisficer if said is None or said > 0.5 else weigher  # the person's own word first
    else:
        index = _weigher_pick(state)
    return index, state.candidates[index]


def _answer_on(state: PastelState, a: int, b: int) -> float | None:
    """The person's last answer on candidates `a` against `b` (1: a preferred), None if never asked."""
    for record in reversed(state.history):
        if record.pair == (a, b) and record.answer == record.answer:  # NaN: skipped
            return record.answer
        if record.pair == (b, a) and record.answer == record.answer:
            return 1.0 - record.answer
    return None


def recommendation_pool(state: PastelState) -> np.ndarray:
    """Return the candidates a recommendation ranges over: the Pareto front, or all with `pareto=False`."""
    return state.front if state.config.pareto else np.arange(len(state.candidates))


def model_picks(state: PastelState) -> tuple[int, int]:
    """Return the candidate indices `(weigher, satisficer)` each model of the person would recommend.

    The weighers' pick has the highest posterior expected score (`posterior.recommend_expected`),
    the satisficers' the highest expected share of the pool its rule ranks below it
    (`satisficing.recommend_satisficing`; the weighers' pick again if the run keeps no rules).
    """
    weigher = _weigher_pick(state)
    return weigher, weigher if state.rule_log_weights is None else _satisficer_pick(state)


def _weigher_pick(state: PastelState) -> int:
    pool = recommendation_pool(state)
    return int(pool[recommend_expected(state.particles, weights(state), state.F[pool])])


def _satisficer_pick(state: PastelState) -> int:
    pool = recommendation_pool(state)
    return int(pool[recommend_satisficing(rules(state.F.shape[1]), state.rule_log_weights, state.F[pool])])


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
        state = step(state, (a, b), ask(user, state.F, state.candidates, a, b))
    index, tree = recommend_tree(state)
    return PastelResult(tree, index, state.F[index].copy(), state, time.perf_counter() - start)
