"""The budgets of the paper's §5 experiments: `ExperimentConfig` (and its `quick()` preset), `ViperSettings`.

What every stage of a sweep reads (`metric`, `runs`, `reference_caches`, `experiments`); its
`settings()` are the key of the reference caches. The grid it runs is in `experiment_grid`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from pastel_lite.envs import ENV_IDS
from pastel_lite.evolve import EvolveConfig
from pastel_lite.experiment_grid import true_preferences
from pastel_lite.pastel import PastelConfig
from pastel_lite.population import population_paths

REFERENCE_SEEDS = "pi0+viper+extremes|pi0+viper"
"""What the reference EAs start from, one EA pair per seeding (part of the cache key; see
`metric.extreme_trees` and `metric.reference_bounds`)."""


@dataclass(frozen=True)
class ViperSettings:
    """The VIPER baseline's arguments (`baselines.viper_baseline`); `settings()` is its cache key."""

    iterations: int = 10
    """DAgger iterations of each VIPER run."""
    episodes: int = 10
    """Episodes rolled out per iteration."""
    max_depth: int | None = None
    """Largest tree depth VIPER runs at (depths 1..max_depth); None for the env's cap."""

    def __post_init__(self) -> None:
        for name in ("iterations", "episodes"):
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ValueError(f"ViperSettings.{name} must be an int >= 1, got {n!r}")
        d = self.max_depth
        if d is not None and (isinstance(d, bool) or not isinstance(d, int) or d < 1):
            raise ValueError(
                f"ViperSettings.max_depth must be None (the env's cap) or an int >= 1, got {d!r}"
            )

    def settings(self) -> dict:
        """Return the keyword arguments of `viper_baseline`, leaving out `max_depth` when it is None.

        This is the key of `viper.json` and what `results/config.json` records, so the default
        (`{"iterations": 10, "episodes": 10}`) matches the caches written before this class.
        """
        return {k: v for k, v in dataclasses.asdict(self).items() if k != "max_depth" or v is not None}


@dataclass(frozen=True)
class ExperimentConfig:
    """Budgets of the reproduction; `quick()` is the minutes-long preset."""

    pastel: PastelConfig = field(default_factory=lambda: PastelConfig(distinct=False))
    """Config of every PASTEL variant (ablations replace its flags); `distinct=False`, as in the committed
    runs (docs/DECISIONS.md, "Pairs a person can tell apart")."""
    reference: EvolveConfig = field(
        default_factory=lambda: EvolveConfig(population=32, elitism=4, generations=30)
    )
    """The reference EA for v_max (theta) and v_min (-theta): a larger budget than a run's."""
    score_episodes: int = 100
    """Episodes of the fixed evaluation every chosen tree is scored with."""
    viper: ViperSettings = field(default_factory=ViperSettings)
    """VIPER baseline arguments (docs/DESIGN.md, "Trees: the initial population, oracles and VIPER")."""
    n_thetas: int | None = None
    """Use this many true preferences (evenly spaced through the 35), None for all."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """The run seeds of every (method, regime, true preference)."""

    def __post_init__(self) -> None:
        n = self.n_thetas
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise ValueError(f"n_thetas must be None (all 35) or an int >= 1, got {n!r}")
        plain = all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in self.seeds)
        if not self.seeds or not plain:
            raise ValueError(f"seeds must be a non-empty tuple of ints >= 0, got {self.seeds!r}")
        if not isinstance(self.viper, ViperSettings):
            raise ValueError(
                f"viper must be a ViperSettings (e.g. ViperSettings(iterations=2, episodes=2)), "
                f"got {self.viper!r}"
            )

    @classmethod
    def quick(cls) -> ExperimentConfig:
        """A few thetas, one seed, small EAs and evaluations."""
        return cls(
            pastel=PastelConfig.quick(),
            reference=EvolveConfig(population=8, elitism=2, generations=4),
            score_episodes=20,
            viper=ViperSettings(iterations=2, episodes=2, max_depth=3),
            n_thetas=3,
            seeds=(0,),
        )

    def thetas(self) -> list[int]:
        """Indices into `true_preferences()` this config runs."""
        n = len(true_preferences())
        k = n if self.n_thetas is None else min(self.n_thetas, n)
        return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))

    def settings(self) -> dict:
        """The fields the cached references depend on (JSON-able), with a fingerprint of each Π0."""
        settings = dict(
            reference=self.reference.settings(),
            score_episodes=self.score_episodes,
            reference_seeds=REFERENCE_SEEDS,
            populations=_population_fingerprints(),
        )
        return json.loads(json.dumps(settings))  # tuples -> lists, as they come back from the cache

    def as_dict(self) -> dict:
        """Return the config as `results/config.json` records it: `asdict`, with `viper.settings()`."""
        return {
            **dataclasses.asdict(self),
            "reference": self.reference.settings(),
            "viper": self.viper.settings(),
        }


def _population_fingerprints() -> dict[str, str]:
    """Short SHA-256 of each shipped population's JSON, so a regenerated Π0 invalidates the cache."""
    return {
        env_id: hashlib.sha256(population_paths(env_id)[0].read_bytes()).hexdigest()[:16]
        for env_id in ENV_IDS
    }
