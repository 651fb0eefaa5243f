"""VIPER (Bastani et al. 2018): extract decision trees from an oracle by Q-weighted DAgger.

Order of one run: iteration 1 rolls out the oracle, every later iteration the tree of the one
before; visited states are labelled with the oracle's action and weighted by `max_a Q - min_a Q`
(how much the choice matters there); the aggregated data is refit by weighted CART each time.
Each iteration keeps at most `STATES_PER_ITERATION` of the visited states (uniformly drawn).
`viper_depths` runs one VIPER per depth in lockstep, so each iteration is one batched rollout;
given one generator per depth it returns exactly the runs of `viper` per depth (its plain
version), given one shared generator the different runs the shipped populations were made with.
`Dataset` and `fit_tree` live in `dataset` (the EA uses them too) and are re-exported here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from pastel_lite.dataset import Dataset, fit_tree
from pastel_lite.envs import env_info
from pastel_lite.oracles import Oracle, get_oracle
from pastel_lite.rollout import rollout_trees
from pastel_lite.trees import Tree, TreeTable, compile_trees
from pastel_lite.vector_rows import rollout_rows

__all__ = ["Dataset", "ViperResult", "best_by_return", "fit_tree", "label", "viper", "viper_depths"]

_SEED_BOUND = 2**31 - 1
STATES_PER_ITERATION = 1000
"""Visited states kept per run and iteration (drawn uniformly; docs/DECISIONS.md, "Oracles and VIPER")."""


def label(obs: np.ndarray, oracle: Oracle) -> Dataset:
    """Return `obs` `(n, obs_dim)` labelled with the oracle's actions and `max_a Q - min_a Q`."""
    obs = np.asarray(obs)
    q = oracle.q_values(obs)
    return Dataset(obs, oracle.act(obs), q.max(axis=1) - q.min(axis=1))


@dataclass(frozen=True, eq=False)
class ViperResult:
    """The tree of every VIPER iteration, in order, and the aggregated labelled states."""

    trees: list[Tree]
    dataset: Dataset

    def __repr__(self) -> str:
        return f"ViperResult({len(self.trees)} trees, {self.dataset!r})"


def viper(
    env_id: str,
    max_depth: int,
    rng: np.random.Generator,
    iterations: int = 10,
    episodes: int = 10,
    states_per_iteration: int = STATES_PER_ITERATION,
) -> ViperResult:
    """Return the `iterations` trees (depth <= `max_depth`) of one VIPER run and its dataset.

    Each iteration rolls out `episodes` episodes and keeps at most `states_per_iteration` of their
    states; rollout seeds, the subsample and CART's `random_state` are drawn from `rng`, so the run
    is a pure function of `rng`'s state.
    """
    return viper_depths(env_id, [max_depth], None, iterations, episodes, states_per_iteration, rngs=[rng])[0]


def viper_depths(
    env_id: str,
    depths: Sequence[int],
    rng: np.random.Generator | None = None,
    iterations: int = 10,
    episodes: int = 10,
    states_per_iteration: int = STATES_PER_ITERATION,
    *,
    rngs: Sequence[np.random.Generator] | None = None,
) -> list[ViperResult]:
    """Return one VIPER run per entry of `depths`, run in lockstep: one batched rollout per iteration.

    The runs share nothing but the rollout: each has its own `episodes` rows and its own data.
    Give exactly one of:

    - `rngs`, one generator per depth: run `j` draws only from `rngs[j]`, in `viper`'s order, so
      it returns exactly `viper(env_id, depths[j], rngs[j], ...)` (the batching is only faster;
      the VIPER baseline's form, `baselines.viper_trees`);
    - `rng`, one generator shared by every run (the shipped initial populations' form, kept so
      they reproduce): each iteration draws one rollout seed for all runs (run `j`'s episodes
      continue after run `j - 1`'s), then each run in turn draws its subsample and CART seed.
      Its trees differ from the per-depth form's: the runs draw from one stream.
    """
    info = env_info(env_id)
    if not depths or any(not 1 <= d <= info.max_depth for d in depths):
        raise ValueError(f"max_depth must be in 1..{info.max_depth} for {env_id}, got {list(depths)}")
    if iterations < 1 or episodes < 1:
        raise ValueError(f"need iterations >= 1 and episodes >= 1, got {iterations} and {episodes}")
    if (rng is None) == (rngs is None):
        raise ValueError("give either rng (one generator shared by every depth) or rngs (one per depth)")
    if rngs is not None and len(rngs) != len(depths):
        raise ValueError(f"rngs needs one generator per depth: got {len(rngs)} for {len(depths)} depths")
    draws = [rng] * len(depths) if rngs is None else list(rngs)
    oracle = get_oracle(env_id)
    run_of_row = np.repeat(np.arange(len(depths)), episodes)
    act = partial(_act_by_oracle, oracle)  # iteration 1 follows the oracle
    trees: list[list[Tree]] = [[] for _ in depths]
    data: list[Dataset | None] = [None] * len(depths)
    for _ in range(iterations):
        if rngs is None:
            seeds = int(rng.integers(_SEED_BOUND)) + np.arange(len(run_of_row))
        else:
            seeds = np.concatenate([int(r.integers(_SEED_BOUND)) + np.arange(episodes) for r in rngs])
        for j, states in enumerate(_visited_states(act, env_id, seeds, run_of_row)):
            draw = draws[j]
            if len(states) > states_per_iteration:
                states = states[np.sort(draw.choice(len(states), states_per_iteration, replace=False))]
            new = label(states, oracle)
            data[j] = new if data[j] is None else data[j].concat(new)
            trees[j].append(fit_tree(data[j], depths[j], int(draw.integers(_SEED_BOUND))))
        table = compile_trees([run[-1] for run in trees])  # acting costs a few array ops per step
        act = partial(_act_by_run, table, run_of_row)
    return [ViperResult(t, d) for t, d in zip(trees, data)]


def _act_by_oracle(oracle: Oracle, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
    return oracle.act(obs)


def _act_by_run(table: TreeTable, run_of_row: np.ndarray, obs: np.ndarray, rows: np.ndarray) -> np.ndarray:
    return table.act(run_of_row[rows], obs)


def _visited_states(
    act: Callable[[np.ndarray, np.ndarray], np.ndarray],
    env_id: str,
    seeds: np.ndarray,
    run_of_row: np.ndarray,
) -> list[np.ndarray]:
    """Roll out one episode per row, seeded `seeds` (row `r` acting by `act(obs, rows)`); return each
    run's states."""
    out, states = rollout_rows(act, env_id, seeds, record_states=True)
    row_of_state = np.repeat(np.arange(len(run_of_row)), out["lengths"])
    return [states[run_of_row[row_of_state] == j] for j in range(run_of_row.max() + 1)]


def best_by_return(trees: list[Tree], env_id: str, n_episodes: int = 100, seed: int = 0) -> Tree:
    """Return the tree with the highest mean return over `n_episodes` common-seed episodes.

    This is the VIPER baseline's answer; ties go to the earliest tree.
    """
    if not trees:
        raise ValueError("best_by_return needs at least one tree, got an empty list")
    returns = rollout_trees(list(trees), env_id, n_episodes, seed=seed).returns
    return trees[int(np.argmax(returns.mean(axis=1)))]
