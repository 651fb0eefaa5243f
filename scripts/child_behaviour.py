"""How many of the EA's new trees play exactly like the parent they came from, and could skip their rollouts.

Runs a few PASTEL runs (β = 10, seed 0; `runs.run_job`, unchanged) while watching the EA: each
child's base parent (the tree a crossover or mutation started from) and every tree's rollouts
in the run's evaluator. A child *plays like its parent* when its episodes' returns and lengths
(and PotholeWorld's lane statistics) are the parent's, episode for episode.

For a sample of children it also checks two exact tests that would tell so before any rollout,
from the parent's own episodes (replayed here, with their states recorded):
- *unreached*: every subtree where the child differs from the parent is one that no state of
  the parent's episodes reaches;
- *replayed*: on every state of the parent's episodes that reaches such a subtree, the child's
  subtree takes the parent's action. Then the child's episodes are the parent's step for step.

Usage: .venv/bin/python scripts/child_behaviour.py [--env CartPole-v1] [--thetas 3 17 30] [--sample 400]
Takes about a minute per CartPole run.
"""

from __future__ import annotations

import argparse
import random

import numpy as np

import pastel_lite.evaluate as evaluate
import pastel_lite.evolve as evolve
from pastel_lite import _worker_cache
from pastel_lite.experiment_config import ExperimentConfig
from pastel_lite.rollout import rollout_policy
from pastel_lite.runs import Job, run_job
from pastel_lite.tree_acting import act
from pastel_lite.tree_paths import reaches, subtree_at
from pastel_lite.trees import Split, Tree


def changed_paths(parent: Tree, child: Tree, path: tuple[int, ...] = ()) -> list[tuple[int, ...]]:
    """The paths of the topmost subtrees where `child` differs from `parent` (same splits above them)."""
    if parent == child:
        return []
    if (
        isinstance(parent, Split)
        and isinstance(child, Split)
        and (parent.feature, parent.threshold) == (child.feature, child.threshold)
    ):
        return changed_paths(parent.left, child.left, path + (0,)) + changed_paths(
            parent.right, child.right, path + (1,)
        )
    return [path]


def main() -> None:
    """Print the shares of children that play like their parent and that each exact test finds."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--thetas", type=int, nargs="+", default=[3, 17, 30])
    parser.add_argument("--sample", type=int, default=400)
    args = parser.parse_args()
    config = ExperimentConfig()
    base: dict[Tree, Tree] = {}
    crossed: dict[int, tuple[Tree, Tree]] = {}  # the last crossover: id(output) -> (output, its parent)
    outcome: dict[Tree, tuple] = {}
    steps: dict[Tree, int] = {}

    crossover = evolve.crossover

    def tracked_crossover(a: Tree, b: Tree, rng: np.random.Generator, **kwargs: object) -> tuple[Tree, Tree]:
        c, d = crossover(a, b, rng, **kwargs)
        crossed.clear()
        crossed.update({id(c): (c, a), id(d): (d, b)})
        base.setdefault(c, a)
        base.setdefault(d, b)
        return c, d

    def tracked(mutate):  # noqa: ANN001, ANN202 (a wrapper of each mutation)
        def wrapper(tree: Tree, rng: np.random.Generator, **kwargs: object) -> Tree:
            child = mutate(tree, rng, **kwargs)
            made, parent = crossed.get(id(tree), (None, tree))
            base.setdefault(child, parent if made is tree else tree)  # a crossover's output, or a parent
            return child

        return wrapper

    features = evaluate.features_from_rollouts

    def recorded(trees, rollouts, env_id):  # noqa: ANN001, ANN202 (the evaluator's features, watched)
        if rollouts.returns.shape[1] <= config.pastel.adaptive.rho:  # the run's evaluator, not the metric's
            arrays = [a for a in (rollouts.returns, rollouts.lengths, rollouts.lane_changes) if a is not None]
            arrays += [] if rollouts.lane_distance is None else [rollouts.lane_distance]
            for i, tree in enumerate(trees):
                outcome.setdefault(tree, tuple(a[i].tobytes() for a in arrays))
                steps.setdefault(tree, int(rollouts.lengths[i].sum()))
        return features(trees, rollouts, env_id)

    evolve.crossover = tracked_crossover
    evolve.MUTATIONS = tuple(tracked(m) for m in evolve.MUTATIONS)
    evaluate.features_from_rollouts = recorded
    for theta_index in args.thetas:
        run_job(Job(args.env, "PASTEL", "beta10", theta_index, 0), config, dict(v_min=0.0, v_max=1.0))

    pairs = [(c, p) for c, p in base.items() if c != p and c in outcome and p in outcome]
    same = [outcome[c] == outcome[p] for c, p in pairs]
    total = sum(steps[c] for c, _ in pairs)
    alike = sum(steps[c] for (c, _), s in zip(pairs, same) if s)
    print(f"{args.env}, PASTEL runs of theta {args.thetas}, seed 0: {len(pairs)} children with a parent")
    print(
        f"  play like their parent: {np.mean(same):.1%} of children, {alike / total:.1%} of their env-steps"
    )

    evaluator = _worker_cache.run_evaluator(args.env, config.pastel.adaptive)
    sample = random.Random(0).sample(range(len(pairs)), min(args.sample, len(pairs)))
    states: dict[Tree, np.ndarray] = {}
    unreached = replayed = wrong = 0
    found_steps = {"unreached": 0, "replayed": 0}
    for i in sample:
        child, parent = pairs[i]
        if parent not in states:
            n = int(evaluator.episodes_of([parent])[0])
            _, states[parent] = rollout_policy(
                lambda obs, tree=parent: act(tree, obs), args.env, n, seed=evaluator.seed, record_states=True
            )
        seen = states[parent]
        paths = changed_paths(parent, child)
        reach = [reaches(parent, path, seen) for path in paths]
        untouched = not any(mask.any() for mask in reach)
        unreached += untouched
        found_steps["unreached"] += steps[child] if untouched else 0
        agrees = all(
            np.array_equal(
                act(subtree_at(parent, path), seen[mask]), act(subtree_at(child, path), seen[mask])
            )
            for path, mask in zip(paths, reach)
        )
        replayed += agrees
        found_steps["replayed"] += steps[child] if agrees else 0
        wrong += agrees and not same[i]  # an exact test that is wrong would be a bug: must stay 0
    k, spent = len(sample), sum(steps[pairs[i][0]] for i in sample)
    print(f"  of {k} sampled children, {sum(same[i] for i in sample)} play like their parent;")
    print(
        f"  the unreached test finds {unreached} ({found_steps['unreached'] / spent:.1%} of their "
        f"env-steps), the replayed test {replayed} ({found_steps['replayed'] / spent:.1%}); {wrong} wrongly"
    )


if __name__ == "__main__":
    main()
