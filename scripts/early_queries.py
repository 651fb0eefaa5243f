"""Where a PASTEL run's learning curve loses: the recommendation against the best tree it already had.

Reruns PASTEL's runs of one env, seed and user noise (β = 10 unless `--regime`; the paper grid's θ;
with `--variant current` each run as `run_job` runs it, so its curve equals the committed one) and,
after every query, scores with the strongest known bounds both the recommended tree and the best
candidate the run had by then. The gap between the two is what picking among the candidates
costs; one minus the best candidate is what the EA has not found yet.

`--variant` tries one change to the loop (docs/DECISIONS.md, "The metric", learning curves):
- `top-K` (K = 1, 64, 4096 or "all"): recommend by the posterior mean over the K heaviest
  particles instead of `posterior.TOP`; the runs themselves do not change.
- `sparse-prior`: particle directions from Dirichlet(0.5) instead of Dirichlet(1).
- `ask-top8`: ask only pairs of the 8 front trees of highest expected score.
- `voi`, `voi+info`: ask the pair of highest expected value of information for the
  recommendation (alone, or summed with the mutual information, each scaled to its largest pair).
- `ask-again`: the pair choice without its tier for pairs already asked, so the information alone
  decides whether asking a pair again is worth it (a noisy person's answers can be checked).
- `ask-direction`: ask the pair whose answer tells most about theta's direction alone, its scale
  (the person's consistency, which ranks no tree) averaged over `posterior.DIRECTION_SCALES`
  values (`posterior.direction_information`). Measured before it became the default
  (`PastelConfig(selection="direction")`); now it asks as `ask-front` does.
- `ask-direction-probit`: the same, with the scale's spread taken by the probit approximation
  (one sigmoid per pair and particle, as the current pair choice pays).
- `ask-front`: the current pair choice (the run's `selection` rule) through the code the `ask-*`
  and `voi*` variants share (a check of that code: its curves equal `current`'s).
- `scored-features`: recommend as now, but from the candidates' scoring features (many more
  episodes, the metric's) instead of the run's estimates of them: what evaluation noise costs.
- `true-theta`: recommend the front tree of highest true utility on the run's features: what not
  knowing theta costs. Neither changes the runs; both are measurements, not methods.
- `range-all`: recommend as now, but with each particle's utilities rescaled between the worst and
  the best of all the run's candidates instead of the front's, nearer the metric's own bounds
  (the runs themselves do not change).
- `oracle-ea`: no answers at all; every one of the run's EAs is driven by the true theta from the
  start, for as many generations as a run gets (`--generations G` per query; default the run's),
  and the front tree of highest true utility on the run's features is recommended: what PASTEL's
  EA can find at this budget if theta were known. A ceiling for the method, not a method.

`--regime R` sets the user's noise as the grid's regimes do (default `beta10`; `eps0.05`, `eps0.25`).
`--fringe W` gives the EA's fringe splits the weight W beside the other mutations (docs/DECISIONS.md,
"Fringe splits"; the default EA gives them 0). `--theta-labels S` sets the share of rebuilds and
removals that read the estimate's own best lanes (docs/DECISIONS.md, "Rebuilding toward the
estimate's lanes"; the default EA gives 0.5 on PotholeWorld; 0 reruns the EA before it).

Usage: .venv/bin/python scripts/early_queries.py [--env CartPole-v1] [--seed 0] [--variant current]
       [--generations G] [--fringe W] [--theta-labels S] [--regime beta10] [--jobs 2] [--out F.json]
Takes about 2 minutes for CartPole's 35 θ on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
from joblib import Parallel, delayed

from pastel_lite import _worker_cache, seeding
from pastel_lite._numeric import sigmoid
from pastel_lite.evolve import init_populations
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.experiment_grid import METHODS, REGIMES
from pastel_lite.experiments import true_preferences
from pastel_lite.metric import normalize, score_features
from pastel_lite.pastel import _evolved, ask, init_state, propose, recommend_tree, step, weights
from pastel_lite.pastel_state import PastelState
from pastel_lite.posterior import (
    TOP,
    _top,
    answer_entropy,
    direction_information,
    draw_particles,
    expected_scores,
    normalised_utilities,
    recommend_expected,
)
from pastel_lite.runs import user_beta
from pastel_lite.selection import PairRule, lowest_fresh_pair
from pastel_lite.strongest_bounds import load_strongest
from pastel_lite.users import SimulatedUser

VARIANTS = ("current", "top-1", "top-64", "top-4096", "top-all", "sparse-prior", "ask-top8", "voi")
VARIANTS += ("voi+info", "ask-front", "ask-again", "ask-direction", "scored-features", "true-theta")
VARIANTS += ("oracle-ea", "range-all", "ask-direction-probit")
ASKING = ("ask-top8", "ask-front", "ask-again", "ask-direction", "ask-direction-probit", "voi", "voi+info")
"""The variants that change the pair choice (through `_propose`)."""


def _recommend(state: PastelState, variant: str, theta: np.ndarray, episodes: int) -> int:
    """The candidate index recommended after a query under `variant` (`theta` the user's, `episodes`
    the metric's)."""
    front = np.asarray(state.front)
    if variant == "true-theta":
        return int(front[np.argmax(state.F[front] @ theta)])
    if variant == "scored-features":
        scored = score_features(state.env_id, [state.candidates[i] for i in front], episodes)
        return int(front[recommend_expected(state.particles, weights(state), scored)])
    if variant == "range-all":  # each particle's utilities rescaled between all candidates, not the front
        _, w, U = normalised_utilities(state.particles, weights(state), state.F)  # U (candidates, P')
        return int(front[np.argmax(U[front] @ w)])
    if not variant.startswith("top-"):
        return recommend_tree(state)[0]
    top = len(state.particles) if variant == "top-all" else int(variant.removeprefix("top-"))
    return int(state.front[recommend_expected(state.particles, weights(state), state.F[state.front], top)])


def _value_of_information(state: PastelState, posterior: np.ndarray, diffs: np.ndarray) -> np.ndarray:
    """Each pair's expected rise of the best front tree's posterior expected score after its answer."""
    thetas, w, U = normalised_utilities(state.particles, posterior, state.F[state.front])  # U (front, P')
    p = sigmoid(diffs @ thetas.T)  # (pairs, P'): the chance the first tree wins
    return (U @ (w * p).T).max(axis=0) + (U @ (w * (1 - p)).T).max(axis=0) - (U @ w).max()


def _direction_information_probit(state: PastelState, posterior: np.ndarray, diffs: np.ndarray) -> np.ndarray:
    """`posterior.direction_information` with the scale's spread taken by the probit approximation
    instead of `posterior.DIRECTION_SCALES` atoms: for a scale of mean m and variance v, the answer's
    chance `E[sigmoid(s z)]` is about `sigmoid(m z / sqrt(1 + pi v z^2 / 8))` (measured: it loses
    what the atoms gain, docs/DECISIONS.md, "What the last targets would take")."""
    thetas, w = _top(state.particles, posterior, TOP)
    scales = thetas.sum(axis=1)  # directions lie on the simplex
    mean = w @ scales
    var = w @ (scales - mean) ** 2
    z = diffs @ (thetas / scales[:, None]).T  # (pairs, P')
    p = sigmoid(mean * z / np.sqrt(1.0 + np.pi * var / 8.0 * z**2))
    return answer_entropy(p @ w) - answer_entropy(p) @ w


def _propose(state: PastelState, variant: str) -> tuple[int, int]:
    """The next pair under `variant` (the experiments' pair choice: the front, no `distinct`)."""
    if variant not in ASKING:
        return propose(state)
    pool, posterior = np.asarray(state.front), weights(state)
    if variant == "ask-top8" and len(pool) > 8:
        scores = expected_scores(state.particles, posterior, state.F[pool])
        pool = pool[np.sort(np.argsort(-scores, kind="stable")[:8])]
    local = {int(c): j for j, c in enumerate(pool)}
    asked = [tuple(local[c] for c in pair) for pair in state.asked if all(c in local for c in pair)]
    asked = [] if variant == "ask-again" else asked  # no tier for asked pairs: the information decides
    F = state.F[pool]
    pairs = np.stack(np.triu_indices(len(pool), k=1), axis=1)
    diffs = F[pairs[:, 0]] - F[pairs[:, 1]]
    if variant == "ask-direction":
        info = direction_information(state.particles, posterior, diffs)
    elif variant == "ask-direction-probit":
        info = _direction_information_probit(state, posterior, diffs)
    else:  # the run's own rule, as `propose` scores it (`PairRule.scores`: lower asked first)
        config = state.config
        rule = PairRule(
            config.selection, state.estimates, config.eta, state.particles, posterior, state.seed, state.t
        )
        info = -rule.scores(F, pairs)
    if variant in ("ask-top8", "ask-front", "ask-again", "ask-direction", "ask-direction-probit"):
        value = info
    else:
        voi = _value_of_information(state, posterior, diffs)
        scaled = voi / max(voi.max(), 1e-12) + info / max(info.max(), 1e-12)
        value = voi + 1e-6 * info if variant == "voi" else scaled
    i, k = lowest_fresh_pair(pairs, -value, F, asked)
    return int(pool[i]), int(pool[k])


def _oracle_ea(
    state: PastelState, theta: np.ndarray, queries: int
) -> tuple[PastelState, list[int], list[int]]:
    """Run `queries` queries' worth of the state's EAs on the true `theta` alone (no answers);
    return the final state, the true-theta pick after each query and the candidates by then."""
    thetas = np.tile(theta, (len(state.estimates), 1))
    populations = init_populations(
        thetas, state.candidates, state.F, state.config.ea(state.env_id).population
    )
    state = dataclasses.replace(state, estimates=thetas, populations=tuple(populations))
    picks, counts = [], []
    for t in range(1, queries + 1):
        state, _ = _evolved(
            dataclasses.replace(state, t=t), thetas, seeding.stream(state.seed, seeding.EVOLVE, t)
        )
        picks.append(_recommend(state, "true-theta", theta, 0))  # reads the run's features: no episodes
        counts.append(len(state.candidates))
    return state, picks, counts


def per_query(
    env_id: str,
    theta_index: int,
    seed: int,
    variant: str = "current",
    generations: int | None = None,
    fringe: float | None = None,
    regime: str = "beta10",
    theta_labels: float | None = None,
) -> tuple[list[float], list[float]]:
    """Return the (recommended, best candidate so far) scores after each query of one PASTEL run
    (`generations`: the EA generations per query, `fringe`: the EA's fringe-split weight,
    `theta_labels`: its share of rebuilds toward the estimate's lanes; default the run's; `regime`:
    the user's noise, one of `REGIMES`)."""
    config = ExperimentConfig()
    theta = true_preferences()[theta_index]
    user = SimulatedUser(theta, user_beta(env_id, theta, regime), seeding.user_stream(seed, theta_index))
    pastel = dataclasses.replace(config.pastel, **METHODS["PASTEL"])
    ea = default = pastel.ea(env_id)
    if generations is not None:
        ea = dataclasses.replace(ea, generations=generations)
    if fringe is not None:
        ea = dataclasses.replace(ea, fringe=fringe)
    if theta_labels is not None:
        ea = dataclasses.replace(ea, theta_labels=theta_labels)
    if ea != default:
        pastel = dataclasses.replace(pastel, evolve=ea)
    evaluator = _worker_cache.run_evaluator(env_id, pastel.adaptive)
    state = init_state(env_id, pastel, seed, _worker_cache.population(env_id), evaluator)
    if variant == "oracle-ea":
        state, picks, counts = _oracle_ea(state, theta, pastel.queries(env_id))
        return _scored(state, theta_index, picks, counts)
    if variant == "sparse-prior":  # init_state's draw from the same stream, directions Dirichlet(0.5)
        rng = seeding.stream(seed, seeding.PARTICLES, 0)
        particles = draw_particles(len(state.particles), state.F.shape[1], rng, concentration=0.5)
        state = dataclasses.replace(state, particles=particles)
    picks = []
    for _ in range(pastel.queries(env_id)):
        a, b = _propose(state, variant)
        state = step(state, (a, b), ask(user, state.F, state.candidates, a, b))
        picks.append(_recommend(state, variant, theta, config.score_episodes))
    return _scored(state, theta_index, picks, [r.n_candidates for r in state.history])


def _scored(
    state: PastelState, theta_index: int, picks: list[int], counts: list[int]
) -> tuple[list[float], list[float]]:
    """The scores of the picked candidates and of the best of the first `counts[t]` after each query
    (candidates only grow), scored like the runs, with the strongest bounds."""
    theta = true_preferences()[theta_index]
    F = score_features(state.env_id, list(state.candidates), ExperimentConfig().score_episodes)
    scores, _ = normalize(F @ theta, load_strongest()[state.env_id][str(theta_index)])
    return [float(scores[i]) for i in picks], [float(scores[:n].max()) for n in counts]


def main() -> None:
    """Print the mean recommended and best-candidate scores at a few queries."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variant", choices=VARIANTS, default="current")
    parser.add_argument("--generations", type=int, help="EA generations per query (default the run's)")
    parser.add_argument("--fringe", type=float, help="the EA's fringe-split weight (default the run's, 0)")
    parser.add_argument(
        "--theta-labels",
        type=float,
        help="the EA's share of rebuilds toward the estimate's lanes (default: the run's)",
    )
    parser.add_argument(
        "--regime", choices=REGIMES, default="beta10", help="the user's noise (default beta10)"
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", help="also write every run's two curves to this JSON file")
    args = parser.parse_args()
    thetas = range(len(true_preferences()))
    options = (args.generations, args.fringe, args.regime, args.theta_labels)
    calls = (delayed(per_query)(args.env, i, args.seed, args.variant, *options) for i in thetas)
    runs = Parallel(n_jobs=args.jobs)(calls)
    recommended, best = (np.array([run[j] for run in runs]) for j in (0, 1))
    mean = recommended.mean(axis=0)
    stays = next((t + 1 for t in range(len(mean)) if (mean[t:] >= 0.95).all()), None)
    label = f"{args.env}, {args.regime}, seed {args.seed}, {args.variant}"
    print(f"{label}: the mean stays >= 0.95 from query {stays}")
    for t in sorted({1, 2, 3, 5, 10, len(mean) // 2, len(mean)}):
        found = best[:, t - 1].mean()
        print(f"after {t:2d} queries: recommended {mean[t - 1]:.3f}, best candidate so far {found:.3f}")
    if args.out:
        with open(args.out, "w") as handle:
            json.dump({"recommended": recommended.tolist(), "best": best.tolist()}, handle)


if __name__ == "__main__":
    main()
