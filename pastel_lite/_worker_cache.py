"""Per-process caches of the experiments: each joblib worker loads Π0 and builds its evaluators once.

Private to `metric` and `runs`: an `Evaluator` caches every tree's features, so reusing one per
(env, purpose) across the jobs a worker runs saves the rollouts of trees it has already seen.
Runs in lockstep (`in_lockstep`) each get their own run evaluators, one per slot, whose rollouts
wait for the other slots' (`lockstep.Lockstep`): a shared evaluator's lock would hold the others.
"""

from __future__ import annotations

import gc
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from pastel_lite import seeding
from pastel_lite.evaluate import AdaptiveConfig, Evaluator
from pastel_lite.lockstep import Lockstep
from pastel_lite.population import Population, load_population
from pastel_lite.rollout import RolloutRequest

_CACHE: dict = {}
_THREAD = threading.local()
"""This thread's lockstep and slot (`in_lockstep`), if it runs one of several runs in lockstep."""


@contextmanager
def in_lockstep(lockstep: Lockstep, slot: int) -> Iterator[None]:
    """Within the block, this thread's run evaluators are slot `slot`'s, their rollouts `lockstep`'s."""
    _THREAD.lockstep = (lockstep, slot)
    try:
        yield
    finally:
        _THREAD.lockstep = None


def _lockstep_rollout(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202 (rollout_trees_watched's arguments)
    """`rollout_trees_watched`, played by this thread's lockstep (see `in_lockstep`)."""
    lockstep, slot = _THREAD.lockstep
    return lockstep.rollout(slot, RolloutRequest(*args, **kwargs))


def population(env_id: str) -> Population:
    """Return the shipped Π0 of `env_id` (loaded once per process)."""
    return _CACHE.setdefault(("population", env_id), load_population(env_id))


def run_evaluator(env_id: str, adaptive: AdaptiveConfig | None) -> Evaluator:
    """Return the evaluator the runs on `env_id` share (the runs' adaptive evaluation): in a
    lockstep, the one of this thread's slot."""
    slot = getattr(_THREAD, "lockstep", None)
    if slot is None:
        return _CACHE.setdefault(("run", env_id, adaptive), Evaluator(env_id, adaptive=adaptive))
    key = ("run", env_id, adaptive, slot[1])
    if key not in _CACHE:
        _CACHE[key] = Evaluator(env_id, adaptive=adaptive, rollouts=_lockstep_rollout)
    return _CACHE[key]


def score_evaluator(env_id: str, episodes: int) -> Evaluator:
    """Return the fixed scoring evaluation: `episodes` episodes from seed `seeding.SCORE_SEED`."""
    key = ("score", env_id, episodes)
    if key not in _CACHE:
        _CACHE[key] = Evaluator(env_id, adaptive=None, seed=seeding.SCORE_SEED, n_episodes=episodes)
    return _CACHE[key]


def settle(owner_pid: int) -> None:
    """In a worker process (any but `owner_pid`), collect the last job's garbage and freeze what survives.

    What survives a job is mostly the evaluators' caches, which grow by hundreds of trees per run;
    a full collection walks every tracked object, so without this a long-lived worker's collections
    grow with its caches and slow every later run (docs/DECISIONS.md, "Twelve runs in lockstep,
    frozen worker caches, a contiguous gather").
    Frozen objects are never collected again, so only what a job leaves behind is frozen, after a
    collection: the collection walks only what is not frozen yet. In `owner_pid` (a notebook, or a
    sweep run without workers) it does nothing, so a user's own process is never frozen.
    """
    if os.getpid() != owner_pid:
        gc.collect()
        gc.freeze()
