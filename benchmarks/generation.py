"""Seconds and env-steps per EA generation for N estimates x K trees, four ways, in one run.

Batched: the N EAs' new trees go to the evaluator in one call per generation (one rollout per
round); unbatched: one `generation` call per estimate. Adaptive vs fixed: the stopping rule vs
`rho` episodes for every tree. Generation 1 warms the cache; later generations are timed (CPU time
of this process, the number the one-core target is about, and wall time, which a busy machine
inflates); "of which
evaluating" is the CPU time inside `Evaluator.features` (rollouts and features), the rest is the
EA's operators and bookkeeping. Adaptive rounds: a first round of `AdaptiveConfig.first`
episodes, then `batch` each; the evaluator plays each round together with the next one
(speculation: one sequential rollout of up to 500 CartPole steps for two rounds), and "discarded"
counts the env-steps of speculative episodes no feature uses (included in env-steps).
A second table checks that adaptive evaluation ranks trees like fixed rho-episode evaluation.

    .venv/bin/python benchmarks/generation.py [--generations G] [--env CartPole-v1]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the latency target states
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time

import numpy as np
from scipy.stats import kendalltau, spearmanr

from pastel_lite.envs import ENV_IDS
from pastel_lite.estimates import init_estimates
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.evolve import EvolveConfig, generation, init_populations
from pastel_lite.population import load_population


def run(env_id: str, batched: bool, adaptive: bool, n_est: int, generations: int, seed: int) -> dict:
    """Time `generations` EA generations after one warm-up generation; return per-generation means."""
    pop = load_population(env_id)
    config = EvolveConfig()
    cfg = AdaptiveConfig()
    ev = Evaluator(env_id, cfg if adaptive else None, n_episodes=cfg.rho)
    rng = np.random.default_rng(seed)
    thetas = np.abs(init_estimates(n_est, 4, rng))  # non-negative: users prefer larger features
    pops = init_populations(thetas, pop.trees, ev.features(pop.trees), config.population)

    def step(pops):
        if batched:
            return generation(thetas, pops, ev, pop.dataset, rng, config)[0]
        return [
            generation(thetas[j : j + 1], [p], ev, pop.dataset, rng, config)[0][0] for j, p in enumerate(pops)
        ]

    pops = step(pops)  # warm-up: the cache now holds the previous generation
    spent = [0.0]  # CPU seconds inside the evaluator (rollouts and features)
    features = ev.features

    def timed_features(trees):
        start = time.process_time()
        out = features(trees)
        spent[0] += time.process_time() - start
        return out

    ev.features = timed_features
    wall, cpu, before = time.perf_counter(), time.process_time(), ev.stats()
    for _ in range(generations):
        pops = step(pops)
    seconds = (time.process_time() - cpu) / generations
    wall = (time.perf_counter() - wall) / generations
    after = ev.stats()
    per = {
        k: (after[k] - before[k]) / generations
        for k in ("env_steps", "discarded_steps", "episodes", "rollout_calls")
    }
    return dict(seconds=seconds, wall=wall, evaluation=spent[0] / generations, **per)


def ranking(env_id: str, seed: int) -> dict:
    """Fixed rho-episode vs adaptive features of the shipped population plus EA offspring."""
    pop = load_population(env_id)
    rho = AdaptiveConfig().rho
    ev = Evaluator(env_id, None, n_episodes=rho)
    rng = np.random.default_rng(seed)
    thetas = np.abs(init_estimates(8, 4, rng))
    pops = init_populations(thetas, pop.trees, ev.features(pop.trees), 16)
    pops, _ = generation(thetas, pops, ev, pop.dataset, rng, EvolveConfig())
    trees = list(dict.fromkeys([*pop.trees, *(t for p in pops for t in p)]))
    fixed, adaptive = Evaluator(env_id, None, n_episodes=rho), Evaluator(env_id, AdaptiveConfig())
    r_fixed, r_adapt = fixed.features(trees)[:, 0], adaptive.features(trees)[:, 0]
    return dict(
        trees=len(trees),
        fixed_steps=fixed.env_steps,
        adaptive_steps=adaptive.env_steps,
        adaptive_discarded=adaptive.discarded_steps,
        fixed_episodes=fixed.episodes,
        adaptive_episodes=adaptive.episodes,
        spearman=spearmanr(r_fixed, r_adapt).statistic,
        kendall=kendalltau(r_fixed, r_adapt).statistic,
    )


def main() -> None:
    """Print both Markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=ENV_IDS, action="append")
    parser.add_argument("--estimates", type=int, default=8)
    parser.add_argument("--generations", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    envs = args.env or list(ENV_IDS)
    print(f"### One generation, N = {args.estimates} estimates x K = 16 trees (cache warm)\n")
    print(
        "| env | batching | evaluation | CPU s / gen | of which evaluating | wall s / gen | env-steps / gen "
        "| of which discarded | episodes / gen | rollout calls / gen |"
    )
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in envs:
        for batched in (True, False):
            for adaptive in (True, False):
                r = run(env_id, batched, adaptive, args.estimates, args.generations, args.seed)
                cells = [
                    env_id,
                    "across estimates" if batched else "per estimate",
                    "adaptive" if adaptive else "fixed rho",
                    f"{r['seconds']:.3f}",
                    f"{r['evaluation']:.3f}",
                    f"{r['wall']:.3f}",
                    f"{r['env_steps']:,.0f}",
                    f"{r['discarded_steps']:,.0f}",
                    f"{r['episodes']:,.0f}",
                    f"{r['rollout_calls']:.1f}",
                ]
                print("| " + " | ".join(cells) + " |")
    print("\n### Adaptive vs fixed rho = 32 episodes: cost and ranking of the return feature\n")
    print(
        "| env | trees | env-steps fixed | env-steps adaptive | of which discarded | episodes fixed "
        "| episodes adaptive | Spearman | Kendall |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for env_id in envs:
        r = ranking(env_id, args.seed)
        print(
            f"| {env_id} | {r['trees']} | {r['fixed_steps']:,} | {r['adaptive_steps']:,} | "
            f"{r['adaptive_discarded']:,} | {r['fixed_episodes']:,} | {r['adaptive_episodes']:,} | "
            f"{r['spearman']:.3f} | {r['kendall']:.3f} |"
        )


if __name__ == "__main__":
    main()
