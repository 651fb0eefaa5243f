"""Runs in lockstep: several runs on threads of one process, their rollouts played together.

gymnasium's vector CartPole step costs nearly as much for 40 rows as for 1,000, and so does each
step of a tree table's descent, so a run's rollouts (a few hundred rows, up to 500 steps each)
pay mostly fixed costs. A `Lockstep` of `n` runs, one thread each, holds every rollout until each
run still going has asked for one (or ended), then plays them all in one `rollout.rollout_many`:
one vector env, one node table, the fixed costs paid once (docs/DECISIONS.md, "Runs in
lockstep"). Rows do not interact, so each run gets exactly the rollouts it would get alone, and
its result is the same bit for bit; only who waits for whom changes. One run's thread runs at a
time (`run` holds the lockstep's lock, which only waiting for a rollout gives up): left to
Python's own lock, the threads passed it back and forth around numpy calls (a sweep of two such
workers spent 28% of its CPU time in the system).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TypeVar

from pastel_lite.rollout import RolloutRequest, Rollouts, rollout_many

__all__ = ["Lockstep"]

T = TypeVar("T")


class Lockstep:
    """A rendezvous of `n` runs (slots `0..n-1`, one thread each) whose rollouts are played together.

    A run's thread calls `run(slot, work)`, and `work` calls `rollout(slot, request)` for each
    rollout: a rollout waits until every run that has not ended is waiting too. Only one thread
    runs at a time: `run` holds the lockstep's lock, and only a waiting rollout gives it up. Each
    merged rollout's thread time is charged to its runs by their rows (`charged`) and counted for
    the thread that played it (`played`), so a run's own time can be told apart.
    """

    def __init__(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"a lockstep needs at least one run, got n={n}")
        self._ready = threading.Condition(threading.RLock())  # the turn to run, given up only by wait()
        self._running = n
        self._waiting: dict[int, RolloutRequest] = {}
        self._results: dict[int, tuple[Rollouts, object] | BaseException] = {}
        self.charged = [0.0] * n
        """Seconds (thread time) of merged rollouts charged to each slot, in proportion to its rows."""
        self.played = [0.0] * n
        """Seconds (thread time) each slot's thread spent playing merged rollouts for every slot."""
        self.merged = 0
        """Merged rollouts played so far."""

    def rollout(self, slot: int, request: RolloutRequest) -> tuple[Rollouts, object]:
        """Return `rollout_trees_watched(*request)`, played beside the other runs' rollouts."""
        with self._ready:
            if slot in self._waiting:
                raise RuntimeError(f"slot {slot} is already waiting for a rollout; one thread per slot")
            self._waiting[slot] = request
            self._play_if_all_wait(slot)
            while slot not in self._results:
                self._ready.wait()
            result = self._results.pop(slot)
        if isinstance(result, BaseException):
            raise result
        return result

    def run(self, slot: int, work: Callable[[], T]) -> T:
        """Return `work()`, run in turn with the other slots' work (one at a time); once it has ended
        (also by an error), the others no longer wait for this slot's rollouts."""
        with self._ready:
            try:
                return work()
            finally:
                self._running -= 1
                self._play_if_all_wait(slot)

    def _play_if_all_wait(self, slot: int) -> None:
        """Play the waiting rollouts on this thread (`slot`'s) once every running run waits."""
        if not self._waiting or len(self._waiting) < self._running:
            return
        batch, self._waiting = self._waiting, {}
        start = time.thread_time()
        try:
            results: list = rollout_many(list(batch.values()))
        except BaseException as error:  # noqa: BLE001 (every waiting run gets the error, none hangs)
            results = [error] * len(batch)
        spent = time.thread_time() - start
        rows = {s: len(r.trees) * r.n_episodes for s, r in batch.items()}
        total = sum(rows.values())
        for s, result in zip(batch, results):
            self._results[s] = result
            self.charged[s] += spent * rows[s] / total
        self.played[slot] += spent
        self.merged += 1
        self._ready.notify_all()
