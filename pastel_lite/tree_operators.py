"""The EA's tree operators (paper §4.3): subtree crossover and five mutations.

Operators take and return immutable trees and keep the depth cap; they share one signature,
`op(tree, rng, *, dataset, max_depth, env_id)` (`crossover` takes two trees). Each draws from
`rng` only, so the same generator state gives the same child. The node listing (`_heights`) and
the float64 copy of the oracle states (`_obs64`) are remembered per tree and per dataset; the
plain versions they must equal, and the draws they must make, are the reference operators in
tests/test_generation_speed_equivalence.py.
"""

from __future__ import annotations

import weakref
from functools import lru_cache

import numpy as np

from pastel_lite.dataset import Dataset, fit_tree
from pastel_lite.envs import env_info
from pastel_lite.trees import Leaf, Path, Split, Tree, depth, reaches, replace_at, simplify, subtree_at

__all__ = [
    "MUTATIONS",
    "crossover",
    "mutate_fringe",
    "mutate_random",
    "mutate_rebuild",
    "mutate_rebuild_group",
    "mutate_remove",
]


def _check_cap(max_depth: int, *trees: Tree) -> None:
    if max_depth < 1:
        raise ValueError(f"max_depth must be at least 1, got {max_depth}; use e.g. MAX_DEPTH[env_id]")
    for tree in trees:
        if _heights(tree)[0][2] > max_depth:
            raise ValueError(f"input tree has depth {depth(tree)}, above max_depth={max_depth}")


_OBS64: weakref.WeakKeyDictionary[Dataset, tuple[np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()


def _obs64(dataset: Dataset) -> np.ndarray:
    """Return `dataset.obs` as float64 in column-major order (made once per dataset), so that each
    feature column `reaches` tests is contiguous."""
    try:
        hit = _OBS64.get(dataset)
    except TypeError:  # a duck-typed dataset without weak references: no cache
        return np.asfortranarray(dataset.obs, dtype=float)
    if hit is None or hit[0] is not dataset.obs:
        hit = (dataset.obs, np.asfortranarray(dataset.obs, dtype=float))
        _OBS64[dataset] = hit
    return hit[1]


def _reaching(tree: Tree, path: Path, dataset: Dataset) -> np.ndarray:
    """`reaches(tree, path, dataset.obs)`, on the dataset's cached float64 copy."""
    return reaches(tree, path, _obs64(dataset))


@lru_cache(maxsize=1 << 12)
def _heights(tree: Tree) -> tuple[tuple[Path, Tree, int], ...]:
    """Return `(path, subtree, depth(subtree))` for every node in preorder, in one pass (remembered:
    tournaments draw the same parents again and again)."""
    out: list = []

    def visit(node: Tree, path: Path) -> int:
        i = len(out)
        out.append(None)
        h = (
            0
            if isinstance(node, Leaf)
            else 1 + max(visit(node.left, path + (0,)), visit(node.right, path + (1,)))
        )
        out[i] = (path, node, h)
        return h

    visit(tree, ())
    return tuple(out)


def _random_node(tree: Tree, rng: np.random.Generator) -> Path:
    paths = _heights(tree)
    return paths[rng.integers(len(paths))][0]


def _majority(actions: np.ndarray, weights: np.ndarray) -> int:
    """Return the weighted majority action (plain counts when all weights are zero)."""
    if weights.sum() <= 0:
        weights = np.ones(len(actions))
    return int(np.argmax(np.bincount(actions, weights=weights)))


def crossover(
    a: Tree,
    b: Tree,
    rng: np.random.Generator,
    *,
    max_depth: int,
    dataset: Dataset | None = None,
    env_id: str | None = None,
) -> tuple[Tree, Tree]:
    """Swap a random subtree of `a` with a random subtree of `b`; both children keep the cap.

    Takes the operators' keywords (`dataset`, `env_id` unused: a swap needs no data).

    The swap points are drawn uniformly among the pairs `(node of a, node of b)` for which both
    children stay within `max_depth` (swapping the roots always qualifies).
    """
    _check_cap(max_depth, a, b)
    na, nb = _heights(a), _heights(b)
    # level of each node and height of the subtree below it
    level_a, height_a = np.array([(len(p), h) for p, _, h in na], dtype=np.int64).T
    level_b, height_b = np.array([(len(p), h) for p, _, h in nb], dtype=np.int64).T
    ok = (level_a[:, None] + height_b[None, :] <= max_depth) & (
        level_b[None, :] + height_a[:, None] <= max_depth
    )
    pairs = np.flatnonzero(ok)  # the pairs in np.argwhere's (row-major) order
    i, k = divmod(int(pairs[rng.integers(len(pairs))]), ok.shape[1])
    (pa, sa, _), (pb, sb, _) = na[i], nb[k]
    return simplify(replace_at(a, pa, sb)), simplify(replace_at(b, pb, sa))


def mutate_random(
    tree: Tree, rng: np.random.Generator, *, dataset: Dataset, max_depth: int, env_id: str
) -> Tree:
    """Redraw a random node: a split gets a random feature and threshold, a leaf a new action.

    Thresholds are uniform over the feature's range in the oracle states reaching the node (all
    states if none does), so both sides stay reachable. A leaf above the depth cap becomes, with
    probability 1/2, a split of two leaves with different actions.
    """
    _check_cap(max_depth, tree)
    info = env_info(env_id)
    path = _random_node(tree, rng)
    node = subtree_at(tree, path)

    here = _reaching(tree, path, dataset)
    if not here.any():
        here = slice(None)

    def random_test() -> tuple[int, float]:
        feature = int(rng.integers(info.obs_dim))
        values = np.asarray(dataset.obs)[here, feature]
        return feature, float(rng.uniform(values.min(), values.max()))

    if isinstance(node, Split):
        new: Tree = Split(*random_test(), node.left, node.right)
    elif len(path) < max_depth and rng.random() < 0.5:
        left, right = rng.choice(info.n_actions, size=2, replace=False)
        new = Split(*random_test(), Leaf(int(left)), Leaf(int(right)))
    else:
        others = [a for a in range(info.n_actions) if a != node.action]
        new = Leaf(int(rng.choice(others)))
    return simplify(replace_at(tree, path, new))


def mutate_rebuild(
    tree: Tree,
    rng: np.random.Generator,
    *,
    dataset: Dataset,
    max_depth: int,
    env_id: str | None = None,
    oracle_actions: np.ndarray | None = None,
    max_states: int = 1000,
    variables: tuple[int, ...] | None = None,
) -> Tree:
    """Refit the subtree at a random node by weighted CART on the oracle data reaching it.

    Labels are `oracle_actions` (default `dataset.actions`, already the oracle's). The fit gets
    the remaining depth budget `max_depth - level` and at most `max_states` of the reaching
    states, drawn uniformly (docs/DECISIONS.md, "EA operators"). With `variables`, the new
    subtree splits only on those observation variables (the others are held constant for CART).
    With no budget left it is the weighted majority leaf; with no data reaching the node, the
    majority leaf of all data.
    """
    _check_cap(max_depth, tree)
    labels = np.asarray(dataset.actions if oracle_actions is None else oracle_actions)
    weights = np.asarray(dataset.weights, dtype=float)
    path = _random_node(tree, rng)
    rows = np.flatnonzero(_reaching(tree, path, dataset))
    budget = max_depth - len(path)
    if len(rows) == 0:
        new: Tree = Leaf(_majority(labels, weights))
    elif budget == 0 or (labels[rows] == labels[rows[0]]).all():
        new = Leaf(_majority(labels[rows], weights[rows]))
    else:
        if len(rows) > max_states:
            rows = np.sort(rng.choice(rows, size=max_states, replace=False))
        obs = dataset.obs[rows]
        if variables is not None:  # a constant column is one CART never splits on
            obs = np.array(obs, dtype=float)
            obs[:, np.setdiff1d(np.arange(obs.shape[1]), variables)] = 0.0
        local = Dataset(obs, labels[rows], weights[rows])
        new = fit_tree(local, budget, random_state=int(rng.integers(2**31 - 1)))
    return simplify(replace_at(tree, path, new))


def mutate_remove(
    tree: Tree,
    rng: np.random.Generator,
    *,
    dataset: Dataset,
    max_depth: int | None = None,
    env_id: str | None = None,
) -> Tree:
    """Replace a random split's subtree by a leaf of its states' weighted majority oracle action.

    A leaf input is relabelled with the majority of all data. Without data reaching the chosen
    node, the majority of all data is used. `max_depth` and `env_id` are unused (a removal never
    deepens a tree); they are accepted so every mutation is called the same way.
    """
    splits = [path for path, node, _ in _heights(tree) if isinstance(node, Split)]
    path = splits[rng.integers(len(splits))] if splits else ()
    mask = _reaching(tree, path, dataset)
    if not mask.any():
        mask = np.ones(len(mask), dtype=bool)
    weights = np.asarray(dataset.weights, dtype=float)
    leaf = Leaf(_majority(np.asarray(dataset.actions)[mask], weights[mask]))
    return simplify(replace_at(tree, path, leaf))


def mutate_rebuild_group(
    tree: Tree, rng: np.random.Generator, *, dataset: Dataset, max_depth: int, env_id: str
) -> Tree:
    """`mutate_rebuild` within one of the env's observation groups (`EnvInfo.obs_groups`), drawn uniformly.

    CartPole's cart-focus feature counts splits on the cart's variables: a subtree refit on the
    cart's variables alone (or the pole's alone) is a step the plain refit, which picks the best
    split on any variable, rarely takes (docs/DECISIONS.md, "Rebuilding within a group of
    variables"). An env without groups gets the plain refit.
    """
    groups = env_info(env_id).obs_groups
    if not groups:
        return mutate_rebuild(tree, rng, dataset=dataset, max_depth=max_depth, env_id=env_id)
    group = groups[int(rng.integers(len(groups)))]
    return mutate_rebuild(tree, rng, dataset=dataset, max_depth=max_depth, env_id=env_id, variables=group)


FRINGE_TAIL = 0.1
"""The largest share of a leaf's oracle states that `mutate_fringe` hands to the new leaf."""
FRINGE_LEAVES = 0.5
"""The chance that `mutate_fringe` splits each leaf (one leaf always is)."""


def mutate_fringe(
    tree: Tree, rng: np.random.Generator, *, dataset: Dataset, max_depth: int, env_id: str
) -> Tree:
    """Split fringes off leaves: a test on a variable sends a leaf's rarest states to another action.

    A fringe is a share of at most `FRINGE_TAIL` of the oracle states reaching the leaf.

    One group is drawn uniformly among `EnvInfo.obs_groups` (any variable without groups). Each
    leaf shallower than the depth cap is split with probability `FRINGE_LEAVES` (one drawn
    uniformly always is), on a variable of the group drawn uniformly, with the share uniform in
    [0, FRINGE_TAIL] and the side (low or high values) at random. The policy changes only where the
    leaves' states are rare, so the child plays nearly as its parent with more splits
    (docs/DECISIONS.md, "Fringe splits"). A tree whose leaves all sit at the depth cap comes back
    unchanged.
    """
    _check_cap(max_depth, tree)
    info = env_info(env_id)
    leaves = [path for path, node, _ in _heights(tree) if isinstance(node, Leaf) and len(path) < max_depth]
    if not leaves:
        return tree
    groups = info.obs_groups or (tuple(range(info.obs_dim)),)
    group = groups[int(rng.integers(len(groups)))]
    chosen = rng.random(len(leaves)) < FRINGE_LEAVES
    chosen[rng.integers(len(leaves))] = True
    obs = _obs64(dataset)
    out = tree
    for path in (p for p, keep in zip(leaves, chosen) if keep):
        feature = int(group[rng.integers(len(group))])
        here = _reaching(tree, path, dataset)
        values = obs[here if here.any() else slice(None), feature]
        share, high = rng.uniform(0.0, FRINGE_TAIL), bool(rng.random() < 0.5)
        threshold = float(np.quantile(values, 1.0 - share if high else share))
        action = subtree_at(tree, path).action
        other = int(rng.choice([a for a in range(info.n_actions) if a != action]))
        left, right = (Leaf(action), Leaf(other)) if high else (Leaf(other), Leaf(action))
        out = replace_at(out, path, Split(feature, threshold, left, right))
    return simplify(out)


MUTATIONS = (mutate_random, mutate_rebuild, mutate_remove, mutate_rebuild_group, mutate_fringe)
"""The mutations, in the order of `EvolveConfig.mutation_probabilities`; each is called
`mutate(tree, rng, *, dataset=..., max_depth=..., env_id=...)`."""
