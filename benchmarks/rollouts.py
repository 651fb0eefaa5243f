"""Env-steps per second: batched `episode_returns` against a plain gymnasium loop.

The plain loop is what one writes without pastel_lite: `gymnasium.make`, one episode after the
other, the tree walked in Python for every step. Both run the same trees (the plain loop on its
own seeds and at most `PLAIN_CAP` episodes, so the check is agreement in distribution). The
batched time is the median of 5 calls (CartPole start states are cached per seed and vector envs
pooled after the first, as in real use where every tree reuses seeds `0..n-1`). Both sides are
timed in CPU seconds of this process (`time.process_time`), so another job on the machine
inflates neither. Prints a Markdown table and fails when mean returns differ by more than 3
standard errors.

    .venv/bin/python benchmarks/rollouts.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium
import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE
from pastel_lite.pothole import oracle_tree
from pastel_lite.rollout import episode_returns, rollout_trees
from pastel_lite.trees import Leaf, Split, Tree

BALANCER = Split(2, 0.0, Split(3, 0.5, Leaf(0), Leaf(1)), Split(3, -0.5, Leaf(0), Leaf(1)))
PLAIN_CAP = 512
"""The plain loop runs at most this many episodes: its steps/s does not depend on the count."""
TREES: dict[str, list[tuple[str, Tree]]] = {
    CARTPOLE: [
        ("pole_angular_velocity split", Split(3, 0.0, Leaf(0), Leaf(1))),
        ("depth-2 balancer", BALANCER),
    ],
    POTHOLE: [
        ("lane 0", Leaf(0)),
        ("oracle tree (depth 4)", oracle_tree()),
    ],
}


def walk(tree: Tree, obs: np.ndarray) -> int:
    """Return the action of `tree` on one observation by walking it in Python."""
    while isinstance(tree, Split):
        tree = tree.left if obs[tree.feature] <= tree.threshold else tree.right
    return tree.action


def plain_returns(tree: Tree, env_id: str, n_episodes: int, seed: int) -> tuple[np.ndarray, int]:
    """Return `(returns (n_episodes,), env-steps)` from a one-episode-at-a-time gymnasium loop."""
    env = gymnasium.make(env_id)
    returns, steps = np.zeros(n_episodes), 0
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(walk(tree, obs))
            returns[i] += reward
            steps += 1
            done = terminated or truncated
    env.close()
    return returns, steps


def timed(fn, *args):
    """Return `(fn(*args), CPU seconds)`."""
    start = time.process_time()
    out = fn(*args)
    return out, time.process_time() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="batch sizes 32 and 128 only")
    args = parser.parse_args()
    sizes = (32, 128) if args.quick else (32, 128, 512, 2048)
    header = ["env", "tree", "episodes", "batched steps/s", "plain steps/s", "ratio"]
    print("| " + " | ".join(header + ["mean return batched", "plain"]) + " |")
    print("|---" * (len(header) + 2) + "|")
    ok = True
    for env_id, trees in TREES.items():
        for name, tree in trees:
            for n in sizes:
                episode_returns(tree, env_id, 4)  # warm up imports and caches
                runs = [timed(episode_returns, tree, env_id, n, 0) for _ in range(5)]
                batched, t_batched = runs[0][0], float(np.median([t for _, t in runs]))
                n_plain = min(n, PLAIN_CAP)
                (plain, steps_p), t_plain = timed(plain_returns, tree, env_id, n_plain, 100_000)
                steps_b = int(rollout_trees([tree], env_id, n).lengths.sum())
                rate_b, rate_p = steps_b / t_batched, steps_p / t_plain
                se_b, se_p = batched.std(ddof=1) / np.sqrt(n), plain.std(ddof=1) / np.sqrt(n_plain)
                agree = abs(batched.mean() - plain.mean()) <= 3 * np.hypot(se_b, se_p) + 1e-9
                ok &= agree
                cells = [env_id, name, str(n), f"{rate_b:,.0f}", f"{rate_p:,.0f}"]
                cells += [f"{rate_b / rate_p:.0f}×", f"{batched.mean():.2f} ± {se_b:.2f}"]
                cells += [f"{plain.mean():.2f} ± {se_p:.2f}" + ("" if agree else " ✗")]
                print("| " + " | ".join(cells) + " |")
    print("\nmean returns agree within 3 s.e." if ok else "\nMISMATCH: mean returns differ")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
