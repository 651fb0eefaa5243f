"""pastel_lite: PASTEL, preference-aligned decision-tree policies, small enough to read.

Importing the package registers PotholeWorld-v0 with gymnasium. The public API is re-exported
here; each name lives in the module of its concept (see docs/API.md). Names from modules that
pull in scikit-learn or ipywidgets load on first use, so `import pastel_lite` stays fast.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

from pastel_lite import pothole as _pothole  # noqa: F401  (registers PotholeWorld-v0)
from pastel_lite.envs import ACTION_NAMES, CARTPOLE, ENV_IDS, MAX_DEPTH, OBS_NAMES, POTHOLE, env_info
from pastel_lite.estimates import (
    cosine_to,
    estimate_spread,
    init_estimates,
    mean_estimate,
    recommend,
    select_pair,
    update,
)
from pastel_lite.features import FEATURE_NAMES, feature_matrix, tree_features
from pastel_lite.pareto import dominates, pareto_front
from pastel_lite.pothole import PotholeWorldEnv, PotholeWorldVectorEnv, value_iteration
from pastel_lite.render import TreeView, behaviour_png, pair_html, print_tree, show_pair, tree_svg
from pastel_lite.rollout import Rollouts, episode_returns, rollout_policy, rollout_trees
from pastel_lite.tree_formats import (
    from_json,
    from_sklearn,
    to_dot,
    to_json,
    to_python,
    to_text,
    trees_from_json,
    trees_to_json,
)
from pastel_lite.trees import (
    Leaf,
    Split,
    Tree,
    TreeTable,
    act,
    compile_trees,
    depth,
    features_used,
    n_leaves,
    simplify,
    validate,
)
from pastel_lite.users import SimulatedUser, noise_beta, prefer_probability

__version__ = "0.1.0"

if TYPE_CHECKING:  # the lazily exported names, so type checkers see their real signatures
    from pastel_lite.baselines import rdps, viper_baseline
    from pastel_lite.evaluate import AdaptiveConfig, Evaluator
    from pastel_lite.evolve import (
        EvolveConfig,
        crossover,
        generation,
        init_populations,
        mutate_random,
        mutate_rebuild,
        mutate_remove,
    )
    from pastel_lite.experiments import normalized_score, true_preferences
    from pastel_lite.oracles import get_oracle
    from pastel_lite.pastel import (
        PastelConfig,
        PastelResult,
        PastelState,
        init_state,
        propose,
        recommend_tree,
        run_pastel,
        step,
    )
    from pastel_lite.population import Population, initial_population, load_population
    from pastel_lite.session import LabelingSession
    from pastel_lite.viper import Dataset, best_by_return
    from pastel_lite.widgets import comparison_widget

_LAZY = {
    "oracles": ("get_oracle",),
    "viper": ("Dataset", "best_by_return"),
    "population": ("Population", "initial_population", "load_population"),
    "evaluate": ("AdaptiveConfig", "Evaluator"),
    "evolve": (
        "EvolveConfig",
        "crossover",
        "mutate_random",
        "mutate_rebuild",
        "mutate_remove",
        "init_populations",
        "generation",
    ),
    "pastel": (
        "PastelConfig",
        "PastelState",
        "PastelResult",
        "init_state",
        "propose",
        "step",
        "recommend_tree",
        "run_pastel",
    ),
    "baselines": ("rdps", "viper_baseline"),
    "experiments": ("normalized_score", "true_preferences"),
    "session": ("LabelingSession",),
    "widgets": ("comparison_widget",),
}
# `viper.viper` and `evolve.evolve` are not re-exported: `pastel_lite.viper` and
# `pastel_lite.evolve` must stay the modules (`from pastel_lite import evolve`).
_LAZY_NAME = {name: module for module, names in _LAZY.items() for name in names}


def __getattr__(name: str) -> Any:
    """Import the module of a lazily exported name on first use."""
    if name in _LAZY_NAME:
        value = getattr(import_module(f"pastel_lite.{_LAZY_NAME[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pastel_lite' has no attribute {name!r}")


__all__ = [
    "ACTION_NAMES",
    "CARTPOLE",
    "ENV_IDS",
    "FEATURE_NAMES",
    "Leaf",
    "MAX_DEPTH",
    "OBS_NAMES",
    "POTHOLE",
    "PotholeWorldEnv",
    "PotholeWorldVectorEnv",
    "Rollouts",
    "SimulatedUser",
    "Split",
    "Tree",
    "TreeTable",
    "TreeView",
    "act",
    "behaviour_png",
    "compile_trees",
    "cosine_to",
    "depth",
    "dominates",
    "env_info",
    "episode_returns",
    "estimate_spread",
    "feature_matrix",
    "features_used",
    "from_json",
    "from_sklearn",
    "init_estimates",
    "mean_estimate",
    "n_leaves",
    "noise_beta",
    "pair_html",
    "pareto_front",
    "prefer_probability",
    "print_tree",
    "recommend",
    "rollout_policy",
    "rollout_trees",
    "select_pair",
    "show_pair",
    "simplify",
    "to_dot",
    "to_json",
    "to_python",
    "to_text",
    "tree_features",
    "tree_svg",
    "trees_from_json",
    "trees_to_json",
    "update",
    "validate",
    "value_iteration",
    *_LAZY_NAME,
]
