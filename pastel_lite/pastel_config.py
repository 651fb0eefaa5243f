"""A PASTEL run's settings: `PastelConfig` (a frozen dataclass, ablations by `dataclasses.replace`).

The paper's budgets (`PAPER_QUERIES`) and the default EA's generations per query
(`GENERATIONS_PER_QUERY`) sit beside it; `PastelConfig.queries` and `PastelConfig.ea` read them.
Why each default is what it is, with the measurements: docs/DECISIONS.md, under the headings named
in the field docstrings.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from pastel_lite.envs import CARTPOLE, POTHOLE, env_info
from pastel_lite.evaluate import AdaptiveConfig
from pastel_lite.evolve import EvolveConfig
from pastel_lite.selection import RULES

PAPER_QUERIES = {POTHOLE: 40, CARTPOLE: 20}
"""The paper's query budget T per env."""
GENERATIONS_PER_QUERY = {POTHOLE: 1, CARTPOLE: 1}
"""EA generations after each query in the default EA: 40 per PotholeWorld run and 20 per CartPole run
at the paper's budgets (CartPole's library already holds what a second generation found)."""
POPULATION = {POTHOLE: (8, 2), CARTPOLE: (16, 4)}
"""The default EA's trees per EA (K) and elitism per env: on PotholeWorld 8 and 2 score within noise
of 16 and 4 in half to two thirds of the time; on CartPole they lost 0.003 (docs/DECISIONS.md,
"Eight trees per PotholeWorld EA")."""
MUTATION_WEIGHTS = {POTHOLE: (0.4, 0.4, 0.2, 0.0, 0.0), CARTPOLE: (0.4, 0.2, 0.2, 0.2, 0.0)}
"""The default EA's mutation weights per env: random split, subtree rebuild, subtree removal,
rebuild within a group of variables (`EvolveConfig.group_rebuild`) and fringe splits
(`EvolveConfig.fringe`, off: docs/DECISIONS.md, "Fringe splits"). On CartPole half the rebuilds
stay within the cart's or the pole's variables (docs/DECISIONS.md, "Rebuilding within a group of
variables"); PotholeWorld has one variable, so no groups."""
THETA_LABELS = {POTHOLE: 0.5, CARTPOLE: 0.0}
"""The share of the default EA's rebuilds and removals that follow each estimate's own best actions
instead of the return oracle's (`EvolveConfig.theta_labels`): half on PotholeWorld, whose return and
slow-lane share are sums over steps that `pothole_solver` solves for; CartPole has no such solver
(docs/DECISIONS.md, "Rebuilding toward the estimate's lanes")."""
LIBRARY = {POTHOLE: False, CARTPOLE: True}
"""Whether a run starts from the env's shipped library of trees beside Π0 when `PastelConfig.library`
is None: on CartPole, where every PASTEL variant and every person scored by θ gain from it; not on
PotholeWorld, where it costs the noisy ε = 0.25 user (docs/DECISIONS.md, "A library of trees for
random preferences")."""


@dataclass(frozen=True)
class PastelConfig:
    """Hyperparameters of a PASTEL run; ablations are `dataclasses.replace(config, flag=...)`."""

    n_estimates: int = 8
    """N, preference estimates in the ensemble (one EA each)."""
    n_queries: int | None = None
    """T, queries per run; None takes the paper's budget (40 PotholeWorld, 20 CartPole)."""
    alpha: float = 1.0
    """Learning rate of the Eq. 8 update (`estimator="sgd"`); docs/DECISIONS.md, "The PASTEL loop"."""
    eta: float = 1.0
    """Step of the hypothetical Eq. 8 updates that score a pair in Eq. 7 (docs/DECISIONS.md, "The
    PASTEL loop")."""
    evolve: EvolveConfig | None = None
    """EA settings; `evolve.generations` run after each query. None is docs/DESIGN.md's EA with the
    env's `POPULATION` (K and elitism), `GENERATIONS_PER_QUERY[env_id]` generations and
    `MUTATION_WEIGHTS` (`ea(env_id)`); see docs/DECISIONS.md, "EA generations per query"."""
    adaptive: AdaptiveConfig | None = field(default_factory=AdaptiveConfig)
    """Adaptive evaluation of new trees (paper Eq. 9-10); None rolls out 32 episodes per tree."""
    use_ea: bool = True
    """False is PASTEL-DTEA: no EA, the candidates stay the initial population."""
    iterative: bool = True
    """False is PASTEL-ITER: one EA pass on the initial estimates before the first query, none after."""
    pareto: bool = True
    """False is PASTEL-PFF: no Pareto filtering; pairs and the recommendation range over all candidates."""
    selection: str = "direction"
    """How the next pair is chosen (`pastel_lite.selection`). "direction" (the default): the pair
    whose answer is most informative about theta's direction under the particle posterior (the
    scale, the person's consistency, ranks no tree); "information" (PASTEL-INFO): about theta,
    scale included; "cosine": the paper's Eq. 7 on the estimates; "random" (PASTEL-CSS): a fresh
    pair uniformly. See docs/DECISIONS.md, "Asking and recommending with a posterior" and "Asking
    about the direction by default"."""
    recommendation: str = "expected"
    """How the tree to recommend is chosen from the front. "expected": the highest posterior mean
    of the normalised utility (`posterior.expected_scores`); "vote": the paper's vote, the tree most
    estimates rank first."""
    particles: int = 32768
    """Particles of the posterior that "direction", "information" and "expected" use (unused
    otherwise); see docs/DECISIONS.md, "Asking and recommending with a posterior"."""
    estimator: str = "anchored"
    """How an answer changes the estimates. "sgd" is the paper's Eq. 8, one gradient step per
    answer; "anchored" refits every estimate on all answers so far, with a Gaussian prior of
    scale `prior_scale` centred on its own initial draw (`estimates.fit_estimates`). See
    docs/DECISIONS.md, "Preference estimates in the loop"."""
    prior_scale: float = 3.0
    """Standard deviation of the anchored estimator's prior (unused by "sgd")."""
    nonnegative: bool = True
    """Keep the estimates in theta >= 0: the features are oriented larger-is-better, so every true
    preference is non-negative (the Pareto filter already assumes it). Initial draws become
    `|U(-r, r)|`; "sgd" clips after each step, "anchored" fits under the bound. False is the
    paper's unconstrained estimates."""
    distinct: bool = True
    """Ask only pairs a person can tell apart (`pastel_lite.distinct`): trees that act alike on the
    oracle data's states are one candidate, the simplest standing for them in pairs; no two
    candidates are compared twice, nor two whose features all lie within 0.01. The
    recommendation is unchanged. False is the pair choice of logs written before the field
    (they replay with False)."""

    forget: float = 1.0
    """gamma in (0, 1]: the answer given `k` queries ago counts `gamma**k` in the anchored fit and
    in the posterior, so a person whose preference drifts is followed; 1 keeps every answer at
    full weight (the paper). The "sgd" estimator's steps do not use it (the posterior, if the run
    keeps one, still forgets); docs/DECISIONS.md, "People who are not Bradley–Terry"."""

    satisficers: float = 0.1
    """Prior probability that the person is a satisficer ("enough of one feature, then the most of
    another"; `pastel_lite.satisficing`) rather than a weigher. With the "expected" recommendation
    the run keeps a posterior over such rules beside the particles, and recommends by it whenever
    it explains the answers better (`satisficing.log_odds` > 0); while its pick then differs from
    the weighers' in a pair not asked yet, that pair is the next question. 0 keeps no rules: the
    runs and recommendations of logs written before the field (they replay with 0). The EAs never
    use it; docs/DECISIONS.md, "Weigher or satisficer?"."""

    library: bool | None = None
    """Start from Π0 and the env's shipped library (`pastel_lite.library`: the trees EAs grew offline
    for random preference directions) as the run's candidates; the EAs are seeded from both. False
    starts from Π0 alone (the paper, and every log written before the field); None takes the env's
    default, `LIBRARY[env_id]` (`uses_library`): True on CartPole, False on PotholeWorld. Run as
    PASTEL-LIB (True) and PASTEL-NOLIB (False); docs/DECISIONS.md, "A library of trees for random
    preferences"."""

    def __post_init__(self) -> None:
        if not 0.0 < self.forget <= 1.0:
            raise ValueError(f"forget must be in (0, 1] (1 forgets nothing), got {self.forget}")
        if not 0.0 <= self.satisficers < 1.0:
            raise ValueError(
                f"satisficers must be in [0, 1) (a prior probability; 0 keeps no satisficer model), "
                f"got {self.satisficers}"
            )
        if self.selection not in RULES:
            raise ValueError(
                f'selection must be "information", "direction", "cosine" (the paper\'s Eq. 7) or "random", '
                f"got {self.selection!r}"
            )
        if self.recommendation not in ("expected", "vote"):
            raise ValueError(
                f'recommendation must be "expected" or "vote" (the paper\'s), got {self.recommendation!r}'
            )
        if self.particles < 1:
            raise ValueError(f"particles must be at least 1, got {self.particles}")
        if self.estimator not in ("anchored", "sgd"):
            raise ValueError(
                f'estimator must be "anchored" or "sgd" (the paper\'s Eq. 8), got {self.estimator!r}'
            )
        if not self.prior_scale > 0:
            raise ValueError(f"prior_scale must be > 0, got {self.prior_scale}")
        if self.n_estimates < 1 or (self.n_queries is not None and self.n_queries < 0):
            raise ValueError(
                f"need n_estimates >= 1 and n_queries >= 0 (or None), got "
                f"{self.n_estimates} and {self.n_queries}"
            )
        if not (self.alpha > 0 and self.eta > 0):
            raise ValueError(f"alpha and eta must be > 0, got alpha={self.alpha}, eta={self.eta}")

    @property
    def uses_posterior(self) -> bool:
        """Whether pair choice or recommendation needs the particle posterior."""
        return self.selection in ("information", "direction") or self.recommendation == "expected"

    @property
    def uses_satisficers(self) -> bool:
        """Whether the recommendation weighs the satisficer model (`satisficers` > 0 and "expected")."""
        return self.satisficers > 0.0 and self.recommendation == "expected"

    def uses_library(self, env_id: str) -> bool:
        """Whether a run on `env_id` starts with the library beside Π0: `library`, or `LIBRARY[env_id]`."""
        env_info(env_id)
        return LIBRARY[env_id] if self.library is None else self.library

    @classmethod
    def quick(cls) -> PastelConfig:
        """A small preset for tests, CI and quick notebooks (smaller EAs, fewer episodes and particles)."""
        return cls(
            evolve=dataclasses.replace(EvolveConfig.quick(), generations=1),
            adaptive=AdaptiveConfig(n_min=4, rho=8),
            particles=4096,
        )

    def ea(self, env_id: str) -> EvolveConfig:
        """Return the EA settings for `env_id`: `evolve`, or the default EA with the env's own settings."""
        env_info(env_id)
        if self.evolve is not None:
            return self.evolve
        *weights, group, fringe = MUTATION_WEIGHTS[env_id]
        population, elitism = POPULATION[env_id]
        return EvolveConfig(
            population=population,
            elitism=elitism,
            generations=GENERATIONS_PER_QUERY[env_id],
            mutation_weights=tuple(weights),
            group_rebuild=group,
            fringe=fringe,
            theta_labels=THETA_LABELS[env_id],
        )

    def answer_counts(self, asked_at: Sequence[int], now: int) -> np.ndarray | None:
        """How much the answers given at queries `asked_at` count at query `now`: `forget ** (now - t)`;
        None when nothing is forgotten (`forget = 1`)."""
        if self.forget == 1.0:
            return None
        return self.forget ** (now - np.asarray(asked_at, dtype=float))

    def queries(self, env_id: str) -> int:
        """Return T for `env_id`: `n_queries`, or the paper's budget when it is None."""
        env_info(env_id)
        return PAPER_QUERIES[env_id] if self.n_queries is None else self.n_queries
