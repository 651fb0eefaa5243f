"""Speculation: the next PASTEL state for every possible answer, computed while a person reads."""

from __future__ import annotations

import threading

from pastel_lite.pastel import PastelState, step


class Speculation:
    """`step(state, pair, o)` for each answer `o` in turn, on a background thread.

    `step` is a pure function of its arguments (the evaluator's cache holds deterministic
    per-tree features), so a speculative result equals the direct call.
    """

    def __init__(self, state: PastelState, pair: tuple[int, int], answers=(1.0, 0.0, 0.5)) -> None:
        self.state, self.pair = state, pair
        self._todo = list(answers)
        self._running: float | None = None
        self._results: dict[float, PastelState] = {}
        self._cond = threading.Condition()
        threading.Thread(target=self._work, daemon=True).start()

    def _work(self) -> None:
        while True:
            with self._cond:
                if not self._todo:
                    self._running = None
                    self._cond.notify_all()
                    return
                o = self._running = self._todo.pop(0)
            try:
                result = step(self.state, self.pair, o)
            except Exception:  # the caller's own `step` call will raise it where it can be seen
                continue
            with self._cond:
                self._results[o] = result
                self._cond.notify_all()

    def result(self, o: float) -> PastelState:
        """The state after answer `o`: ready, awaited if running, else computed here and now."""
        with self._cond:
            self._todo = []
            self._cond.wait_for(lambda: o in self._results or self._running != o)
            if o in self._results:
                return self._results[o]
        return step(self.state, self.pair, o)

    def cancel(self) -> None:
        """Start no further step (a running one finishes in the background and is dropped)."""
        with self._cond:
            self._todo = []
