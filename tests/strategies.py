"""Hypothesis strategies for tree policies, shared by the test files (`from tests.strategies import ...`)."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from pastel_lite.envs import CARTPOLE, POTHOLE, env_info
from pastel_lite.trees import Leaf, Split, Tree, nodes

OBS_RANGE = {CARTPOLE: (-3.0, 3.0), POTHOLE: (0.0, 50.0)}
"""Range the strategies draw thresholds and observations from, per env."""


def thresholds(env_id: str) -> st.SearchStrategy[float]:
    """Finite thresholds in the env's `OBS_RANGE`, often round numbers so observations can tie."""
    lo, hi = OBS_RANGE[env_id]
    grid = st.integers(int(lo * 4), int(hi * 4)).map(lambda k: k / 4)
    return st.one_of(grid, st.floats(lo, hi, allow_nan=False, allow_infinity=False))


def random_trees(env_id: str, max_depth: int | None = None) -> st.SearchStrategy[Tree]:
    """Valid trees for `env_id` of depth at most `max_depth` (default: the env's cap)."""
    info = env_info(env_id)
    cap = info.max_depth if max_depth is None else max_depth
    leaves = st.builds(Leaf, st.integers(0, info.n_actions - 1))
    trees: st.SearchStrategy[Tree] = leaves
    for _ in range(cap):  # one level at a time keeps the strategy linear in depth
        trees = st.one_of(
            leaves, st.builds(Split, st.integers(0, info.obs_dim - 1), thresholds(env_id), trees, trees)
        )
    return trees


@st.composite
def observations(draw: st.DrawFn, env_id: str, tree: Tree | None = None, max_rows: int = 32) -> np.ndarray:
    """An `(n, obs_dim)` batch in `OBS_RANGE`, with the tree's thresholds mixed in to hit ties."""
    info = env_info(env_id)
    lo, hi = OBS_RANGE[env_id]
    n = draw(st.integers(1, max_rows))
    obs = np.array(draw(st.lists(thresholds(env_id), min_size=n * info.obs_dim, max_size=n * info.obs_dim)))
    obs = obs.reshape(n, info.obs_dim)
    if tree is not None:
        for _, node in nodes(tree):
            if isinstance(node, Split):
                row = draw(st.integers(0, n - 1))
                obs[row, node.feature] = node.threshold
    return np.clip(obs, lo, hi)


@st.composite
def trees_with_observations(draw: st.DrawFn) -> tuple[str, Tree, np.ndarray]:
    """`(env_id, tree, obs)`: a random env, a valid tree for it, and a batch that hits its thresholds."""
    env_id = draw(st.sampled_from([CARTPOLE, POTHOLE]))
    tree = draw(random_trees(env_id))
    return env_id, tree, draw(observations(env_id, tree))
