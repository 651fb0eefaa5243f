"""The labelling view: core ipywidgets around a `LabelingSession` (no custom JavaScript).

For each query the view shows the two trees (drawn at their natural size in a scrolling box, so
labels keep their size; the text rules on demand, and by default for trees of more than
`TEXT_RULES_LEAVES` leaves), a picture of what each tree does in one episode
(`render.behaviour_png`) and its features. Below: one belief — the particle posterior that picks
the pairs and the recommendation — as each feature's mean share of weight with its 10-90 %
band; how sure PASTEL is of its recommendation; and how much the current question would tell.

**Sure enough** means: the posterior probability that the recommended tree scores within
`TOL` (normalised score) of the best front tree is at least `SURE_CONFIDENCE`, and the current
question's expected information is below `SURE_BITS`. The view then says so and highlights
Finish; the person may press Finish at any time.

Answer buttons run the session's next step on a background thread so the kernel keeps
receiving clicks; a click that arrives while a step runs is ignored, never queued. With a
speculating session, a second thread draws the trees and pictures of the pairs the speculation
will show next, so the next pair appears without drawing.

How one tree is drawn is in `tree_panels`, the belief and "sure enough" in `belief_view`; their
public names are re-exported here.
"""

from __future__ import annotations

import html
import inspect
import threading
import time
from collections.abc import Callable

import ipywidgets as widgets

from pastel_lite.belief_view import (  # noqa: F401  (re-exported: the view's belief lives there)
    _BELIEFS,
    SURE_BITS,
    SURE_CONFIDENCE,
    TOL,
    Belief,
    belief,
    belief_html,
    belief_svg,
    weight_shares,
)
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.pastel import PastelState, propose, recommend_tree
from pastel_lite.session import LabelingSession
from pastel_lite.tree_panels import (  # noqa: F401  (re-exported: how the view draws one tree)
    _ERR,
    _OK,
    TEXT_RULES_LEAVES,
    TREE_BOX_HEIGHT,
    _titled,
    feature_table,
    natural_svg,
    png_img,
    tree_block,
)

BUTTONS = {"left": "Left is better", "right": "Right is better", "same": "About the same"}


class ComparisonWidget(widgets.VBox):
    """The labelling view of `session`: the pair, answer buttons, the belief and the recommendation.

    `background=False` runs each step on the caller's thread (simple to script; no busy window).
    `on_finish(session)` is called once, the first time Finish is pressed. Sure enough (the
    view says so and highlights Finish): P(recommendation within `TOL` of the best front tree)
    >= `SURE_CONFIDENCE` and the current question's information < `SURE_BITS` bits.
    """

    def __init__(
        self,
        session: LabelingSession,
        background: bool = True,
        on_finish: Callable[[LabelingSession], object] | None = None,
    ) -> None:
        self.session = session
        self.background = background
        self.on_finish = on_finish
        self.finish_count = 0
        """Times Finish completed (`on_finish` fires on the first)."""
        self.ignored = 0
        """Clicks that arrived while busy and were dropped."""
        self.shown_query = 0
        """The 1-based query number the view shows (answers are checked against it)."""
        self.belief: Belief | None = None
        """What the view shows PASTEL believes now."""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._generation = 0
        self.prefetching: threading.Thread | None = None
        """The thread drawing the next pairs while the person reads (None without speculation)."""
        self.names = FEATURE_NAMES[session.env_id]
        self.progress = widgets.HTML()
        self.status = widgets.HTML()
        self.left = widgets.HTML(layout=widgets.Layout(width="50%", padding="0 8px"))
        self.right = widgets.HTML(layout=widgets.Layout(width="50%", padding="0 8px"))
        self.buttons = {
            c: widgets.Button(
                description=d,
                button_style="primary" if c != "same" else "",
                layout=widgets.Layout(width="150px"),
            )
            for c, d in BUTTONS.items()
        }
        self.undo_button = widgets.Button(
            description="Undo", icon="undo", layout=widgets.Layout(width="90px")
        )
        self.finish_button = widgets.Button(
            description="Finish", icon="check", layout=widgets.Layout(width="110px")
        )
        for choice, button in self.buttons.items():
            button.on_click(lambda _, c=choice: self._run(lambda: self._answer(c)))
        self.undo_button.on_click(lambda _: self._run(self._undo))
        self.finish_button.on_click(lambda _: self._run(self._finish))
        self.plot = widgets.HTML(layout=widgets.Layout(width="460px", padding="0 8px"))
        self.recommended = widgets.HTML(layout=widgets.Layout(padding="0 8px", flex="1"))
        self.finished = widgets.HTML()
        controls = [
            self.buttons["left"],
            self.buttons["same"],
            self.buttons["right"],
            self.undo_button,
            self.finish_button,
        ]
        super().__init__(
            [
                self.progress,
                widgets.HBox([self.left, self.right], layout=widgets.Layout(align_items="flex-start")),
                widgets.HBox(controls, layout=widgets.Layout(margin="6px 0")),
                self.status,
                widgets.HBox([self.plot, self.recommended], layout=widgets.Layout(align_items="flex-start")),
                self.finished,
            ]
        )
        self._refresh()
        self._set_busy(False)

    @property
    def all_buttons(self) -> list[widgets.Button]:
        """The five buttons: left, right, same, undo, finish."""
        return [*self.buttons.values(), self.undo_button, self.finish_button]

    @property
    def busy(self) -> bool:
        """True while a step runs (buttons disabled, clicks ignored)."""
        return self._lock.locked()

    def _run(self, action: Callable[[], object]) -> None:
        if not self._lock.acquire(blocking=False):
            self.ignored += 1
            return
        self._set_busy(True)
        if self.background:
            self._thread = threading.Thread(target=self._work, args=(action,), daemon=True)
            self._thread.start()
        else:
            self._work(action)

    def _work(self, action: Callable[[], object]) -> None:
        error = ""
        try:
            action()
        except Exception as exc:  # shown to the person; the session stays usable
            error = f'<span style="color:{_ERR}">{html.escape(str(exc))}</span>'
        try:
            self._refresh()
        except Exception as exc:
            error = f'<span style="color:{_ERR}">could not draw the view: {html.escape(str(exc))}</span>'
        finally:
            self._set_busy(False, error)
            self._lock.release()

    def _check_current(self, what: str) -> None:
        now = self.session.t + 1
        if self.shown_query != now:
            raise ValueError(
                f"this view shows query {self.shown_query}, but the session has moved on to "
                f"query {now} (answered elsewhere, e.g. in another widget): nothing was "
                f"{what}. The view now shows the current pair."
            )

    def _answer(self, choice: str) -> None:
        answer = self.session.answer
        if "query" in inspect.signature(answer).parameters:
            answer(choice, query=self.shown_query)
        else:
            self._check_current("answered")
            answer(choice)

    def _undo(self) -> None:
        self._check_current("undone")
        self.session.undo()

    def wait(self, timeout: float | None = None) -> None:
        """Block until the running step (if any) has finished and the view is redrawn."""
        if self._thread is not None:
            self._thread.join(timeout)

    def _set_busy(self, busy: bool, error: str = "") -> None:
        s = self.session
        for button in self.buttons.values():
            button.disabled = busy or s.done
        self.undo_button.disabled = busy or s.t == 0
        self.finish_button.disabled = busy
        self.finish_button.button_style = "success" if self.belief is not None and self.belief.sure else ""
        if busy:
            self.status.value = '<span style="color:#a60">&#9203; computing the next pair&hellip;</span>'
        elif error:
            self.status.value = error
        elif s.done:
            self.status.value = (
                f'<span style="color:{_OK}">all queries answered: press Finish (or Undo)</span>'
            )
        else:
            self.status.value = f'<span style="color:{_OK}">ready: which tree would you rather use?</span>'

    def _refresh(self) -> None:
        s = self.session
        self.shown_query = s.t + 1
        if s.done:
            self.progress.value = (
                f"<h3 style='margin:4px 0'>All {s.n_queries} queries answered</h3>"
                "Press <b>Finish</b> to export the recommended tree, or <b>Undo</b>."
            )
            self.left.value = self.right.value = ""
        else:
            self.progress.value = (
                f"<h3 style='margin:4px 0'>Query {s.t + 1} of {s.n_queries}</h3>"
                f"Which policy for {html.escape(s.env_id)} would you rather use? "
                "Features: larger is better."
            )
            (left, right), (f_left, f_right) = s.pair, s.pair_features
            self.left.value = _titled(left, s.env_id, "Left") + feature_table(f_left, self.names, f_right)
            self.right.value = _titled(right, s.env_id, "Right") + feature_table(f_right, self.names, f_left)
        self.belief = belief(s.state, s.pair_index)
        self.plot.value = belief_html(self.belief, self.names, s.done)
        score = (
            ""
            if self.belief is None
            else (
                f'<div style="font-size:13px">by the rule your answers fit, better than '
                f"{100 * self.belief.rule_share:.0f} % of the current front</div>"
                if self.belief.rule_share is not None
                else f'<div style="font-size:13px">expected normalised score {self.belief.score:.2f} '
                "(1 = the best tree of the current front for what you value)</div>"
            )
        )
        self.recommended.value = _titled(s.recommendation(), s.env_id, "Recommended now") + score
        self._generation += 1
        if s.speculate and not s.done:
            self.prefetching = threading.Thread(target=self._prefetch, args=(self._generation,), daemon=True)
            self.prefetching.start()

    def _prefetch(self, generation: int, timeout: float = 60.0) -> None:
        """Draw the pairs and recommendations of the states the session speculates on (warms the caches)."""
        deadline, seen = time.monotonic() + timeout, set()
        while generation == self._generation and time.monotonic() < deadline and len(seen) < 3:
            for state in _speculated_states(self.session):
                if id(state) in seen or generation != self._generation:
                    continue
                seen.add(id(state))
                try:
                    pair = propose(state) if state.t < self.session.n_queries else None
                    belief(state, pair)
                    trees = [recommend_tree(state)[1]]
                    trees += [] if pair is None else [state.candidates[i] for i in pair]
                    for tree in trees:
                        tree_block(tree, state.env_id)
                except Exception:  # the view draws (and reports) it itself when it is shown
                    pass
            time.sleep(0.05)

    def _finish(self) -> None:
        json_path, py_path = self.session.export()
        self.finished.value = (
            f"<b>Recommendation after {self.session.t} answers</b> exported to "
            f"<code>{html.escape(str(json_path))}</code> and "
            f"<code>{html.escape(str(py_path))}</code>"
            + _titled(self.session.recommendation(), self.session.env_id, "")
        )
        self.finish_count += 1
        if self.finish_count == 1 and self.on_finish is not None:
            self.on_finish(self.session)


def _speculated_states(session: LabelingSession) -> list[PastelState]:
    """The next states the session's speculation has computed so far ([] when it keeps none)."""
    results = getattr(getattr(session, "_speculation", None), "_results", None)
    return list(dict(results).values()) if results else []


def comparison_widget(
    session: LabelingSession,
    background: bool = True,
    on_finish: Callable[[LabelingSession], object] | None = None,
) -> ComparisonWidget:
    """Return the ipywidgets view of `session` (an `ipywidgets.VBox`); see `ComparisonWidget`."""
    return ComparisonWidget(session, background=background, on_finish=on_finish)
