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
"""

from __future__ import annotations

import base64
import html
import inspect
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import ipywidgets as widgets
import numpy as np

from pastel_lite import render
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.pastel import PastelState, propose, recommend_tree, weights
from pastel_lite.posterior import (
    answer_information, expected_scores, recommendation_confidence, share_quantiles,
)
from pastel_lite.session import LabelingSession
from pastel_lite.trees import Tree, depth, n_leaves

BUTTONS = {"left": "Left is better", "right": "Right is better", "same": "About the same"}
SURE_CONFIDENCE = 0.95
"""Sure enough: P(recommended tree within `TOL` of the best front tree) at least this..."""
SURE_BITS = 0.05
"""...and the current question's expected information below this many bits."""
TOL = 0.02
"""Normalised score (0 = worst front tree, 1 = best) within which a tree counts as the best."""
TEXT_RULES_LEAVES = 15
"""Trees with more leaves show their text rules first (the drawing stays one click away)."""
TREE_BOX_HEIGHT = 340
"""Height in px of the scrolling box a tree is drawn in."""
_BAR, _GREY, _OK, _ERR = "#4c72b0", "#999", "#080", "#b00"


def feature_table(f: np.ndarray, names: tuple[str, ...], other: np.ndarray | None = None) -> str:
    """HTML table of the feature values `f` (d,) in [0, 1] with bars; bold where `f` beats `other`."""
    rows = []
    for name, value, rival in zip(names, f, other if other is not None else f):
        weight = "bold" if value > rival else "normal"
        bar = f'<div style="background:{_BAR};width:{100 * value:.0f}px;height:10px"></div>'
        rows.append(f'<tr><td style="padding-right:8px">{html.escape(name)}</td>'
                    f'<td style="font-weight:{weight};text-align:right;padding-right:8px">{value:.3f}</td>'
                    f'<td style="width:104px">{bar}</td></tr>')
    return f'<table style="font-size:13px">{"".join(rows)}</table>'


def natural_svg(svg: str) -> str:
    """Return Graphviz SVG markup that keeps its natural size (page CSS may not shrink it)."""
    return svg.replace("<svg ", '<svg style="max-width:none;height:auto" ', 1)


def png_img(png: bytes, alt: str) -> str:
    """Return an `<img>` element showing `png` inline (a data URL), at most its column's width."""
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}" style="max-width:100%">'


@lru_cache(maxsize=512)
def tree_block(tree: Tree, env_id: str, picture: bool = True) -> str:
    """HTML of `tree` for the view: the drawing (natural size, scrolling), text rules, behaviour picture.

    The text rules are a toggle (`<details>`), open first for trees of more than
    `TEXT_RULES_LEAVES` leaves; without Graphviz only the rules are shown. Cached per tree.
    """
    svg = render.svg_or_none(tree, env_id)
    if svg is None:
        parts = [render.text_html(tree, env_id)]
    else:
        big = n_leaves(tree) > TEXT_RULES_LEAVES
        box = (f'<div style="overflow:auto;max-height:{TREE_BOX_HEIGHT}px;border:1px solid #eee">'
               f"{natural_svg(svg)}</div>")
        rules = (f'<div style="overflow:auto;max-height:{TREE_BOX_HEIGHT}px;font-size:13px">'
                 f'{render.text_html(tree, env_id, notice="")}</div>')
        parts = [_toggle("drawing", box, False), _toggle("text rules", rules, True)] if big else [
            box, _toggle("text rules", rules, False)]
    if picture:
        parts.append('<div style="font-size:12px;color:#555;margin-top:4px">one episode:</div>'
                     + png_img(render.behaviour_png(tree, env_id), "what the tree does in one episode"))
    return "".join(parts)


def _toggle(summary: str, body: str, open_: bool) -> str:
    return (f'<details{" open" if open_ else ""}><summary style="cursor:pointer;font-size:13px">'
            f"{summary}</summary>{body}</details>")


def _titled(tree: Tree, env_id: str, caption: str) -> str:
    title = (f'<div style="font-weight:bold">{html.escape(caption)} <span style="font-weight:normal;'
             f'color:#666">(depth {depth(tree)}, {n_leaves(tree)} leaves)</span></div>')
    return title + tree_block(tree, env_id)


def weight_shares(thetas: np.ndarray) -> np.ndarray:
    """Return each row of `thetas` (n, d) divided by its sum of absolute weights (zero rows stay 0)."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    total = np.abs(thetas).sum(axis=1, keepdims=True)
    return np.divide(thetas, total, out=np.zeros_like(thetas), where=total > 0)


@dataclass(frozen=True)
class Belief:
    """What the view says PASTEL believes in a state (see `belief`)."""

    mean: np.ndarray
    """(d,) posterior mean share of weight per feature."""
    band: np.ndarray
    """(2, d) its 10 % and 90 % posterior quantiles."""
    estimates: np.ndarray
    """(N, d) the anchored estimates' shares of weight (they steer the EAs)."""
    score: float
    """The recommended tree's expected normalised score among the front (1 = best)."""
    confidence: float
    """Posterior probability that the recommended tree is within `TOL` of the best front tree."""
    bits: float | None
    """Expected information of the current question's answer in bits (None: no question)."""

    @property
    def sure(self) -> bool:
        """True when the view should say PASTEL is sure enough (see the module docstring)."""
        return self.confidence >= SURE_CONFIDENCE and (self.bits is None or self.bits < SURE_BITS)


_BELIEFS: "OrderedDict[tuple[int, frozenset | None], tuple[PastelState, Belief | None]]" = OrderedDict()
_BELIEFS_LOCK = threading.Lock()


def belief(state: PastelState, pair: tuple[int, int] | None) -> Belief | None:
    """Return the `Belief` of `state` with `pair` (candidate indices) asked, or None without a posterior.

    The last few are cached per state object (the view's prefetch computes them in advance).
    """
    key = (id(state), None if pair is None else frozenset(pair))
    with _BELIEFS_LOCK:
        hit = _BELIEFS.get(key)
    if hit is not None and hit[0] is state:
        return hit[1]
    result = _belief(state, pair)
    with _BELIEFS_LOCK:
        _BELIEFS[key] = (state, result)  # holding `state` keeps its id from being reused
        while len(_BELIEFS) > 16:
            _BELIEFS.popitem(last=False)
    return result


def _belief(state: PastelState, pair: tuple[int, int] | None) -> Belief | None:
    if state.particles is None:
        return None
    w = weights(state)
    pool = state.front if state.config.pareto else np.arange(len(state.candidates))
    index = int(np.flatnonzero(pool == recommend_tree(state)[0])[0])
    F = state.F[pool]
    bits = None
    if pair is not None:
        diff = (state.F[pair[0]] - state.F[pair[1]])[None]
        bits = float(answer_information(state.particles, w, diff)[0] / np.log(2))
    return Belief(w @ state.particles.directions, share_quantiles(state.particles, w, (0.1, 0.9)),
                  weight_shares(state.estimates), float(expected_scores(state.particles, w, F)[index]),
                  recommendation_confidence(state.particles, w, F, index, TOL), bits)


def belief_svg(b: Belief, names: tuple[str, ...]) -> str:
    """Return an SVG chart of `b`: per feature a bar (posterior mean share), a line (10-90 %)
    and small grey dots (the anchored estimates)."""
    lo = min(0.0, float(b.estimates.min()))
    x0, width, row = 128, 280, 30
    height = 26 + row * len(names)

    def x(share: float) -> float:
        return x0 + width * (share - lo) / (1.0 - lo)

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{x0 + width + 16}" height="{height}" '
             'font-family="Helvetica, Arial, sans-serif" font-size="12">']
    for tick in (0.0, 0.25, 0.5, 0.75, 1.0):
        parts.append(f'<line x1="{x(tick):.1f}" y1="4" x2="{x(tick):.1f}" y2="{height - 18}" stroke="#ddd"/>'
                     f'<text x="{x(tick):.1f}" y="{height - 5}" text-anchor="middle" fill="#555">'
                     f"{tick:g}</text>")
    for j, name in enumerate(names):
        y = 8 + row * j
        q10, q90 = b.band[0, j], b.band[1, j]
        parts.append(
            f'<text x="{x0 - 8}" y="{y + 13}" text-anchor="end">{html.escape(name.replace("_", " "))}</text>'
            f'<rect x="{x(0):.1f}" y="{y + 3}" width="{x(b.mean[j]) - x(0):.1f}" height="12" fill="{_BAR}"'
            ' fill-opacity="0.75"/>'
            '<g stroke="#000" stroke-width="2">'
            f'<line x1="{x(q10):.1f}" y1="{y + 9}" x2="{x(q90):.1f}" y2="{y + 9}"/>'
            f'<line x1="{x(q10):.1f}" y1="{y + 4}" x2="{x(q10):.1f}" y2="{y + 14}"/>'
            f'<line x1="{x(q90):.1f}" y1="{y + 4}" x2="{x(q90):.1f}" y2="{y + 14}"/></g>')
        parts += [f'<circle cx="{x(s):.1f}" cy="{y + 20}" r="2" fill="{_GREY}"/>' for s in b.estimates[:, j]]
    return "".join(parts) + "</svg>"


def belief_html(b: Belief | None, names: tuple[str, ...], done: bool) -> str:
    """Return the plot and the sentences under it: what PASTEL believes and how sure it is."""
    if b is None:
        return ("<i>This configuration keeps no posterior (the paper's selection and vote), so the view "
                "cannot say how sure PASTEL is.</i>")
    question = ("" if b.bits is None else
                f" The current question's answer would tell it <b>{b.bits:.2f} bits</b> on average.")
    lines = [
        '<div style="font-weight:bold;font-size:13px">What PASTEL thinks you value</div>',
        belief_svg(b, names),
        '<div style="font-size:12px;color:#444;max-width:440px">Bar: the posterior mean share of your '
        "weight on each feature; black line: the range it lies in with 80 % probability (10-90 %). "
        "The posterior picks the questions and the recommendation. Grey dots: the anchored estimates "
        "that only steer the search for new trees.</div>",
        f'<div style="font-size:13px;margin-top:6px;max-width:440px">PASTEL is <b>{100 * b.confidence:.0f} %'
        f"</b> sure the recommended tree is within {TOL} of the best tree it knows (normalised score: "
        f"1 = best, 0 = worst tree of the current front).{question}</div>",
    ]
    if b.sure:
        lines.append(f'<div style="color:{_OK};font-weight:bold;font-size:13px;margin-top:4px">Sure enough: '
                     "more answers are unlikely to change the recommendation. Press Finish when you like."
                     "</div>")
    elif done:
        lines.append('<div style="font-size:13px;margin-top:4px">All questions answered.</div>')
    return "".join(lines)


class ComparisonWidget(widgets.VBox):
    """The labelling view of `session`: the pair, answer buttons, the belief and the recommendation.

    `background=False` runs each step on the caller's thread (simple to script; no busy window).
    `on_finish(session)` is called once, the first time Finish is pressed. Sure enough (the
    view says so and highlights Finish): P(recommendation within `TOL` of the best front tree)
    >= `SURE_CONFIDENCE` and the current question's information < `SURE_BITS` bits.
    """

    def __init__(self, session: LabelingSession, background: bool = True,
                 on_finish: Callable[[LabelingSession], object] | None = None) -> None:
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
        self.buttons = {c: widgets.Button(description=d, button_style="primary" if c != "same" else "",
                                          layout=widgets.Layout(width="150px"))
                        for c, d in BUTTONS.items()}
        self.undo_button = widgets.Button(description="Undo", icon="undo",
                                          layout=widgets.Layout(width="90px"))
        self.finish_button = widgets.Button(description="Finish", icon="check",
                                            layout=widgets.Layout(width="110px"))
        for choice, button in self.buttons.items():
            button.on_click(lambda _, c=choice: self._run(lambda: self._answer(c)))
        self.undo_button.on_click(lambda _: self._run(self._undo))
        self.finish_button.on_click(lambda _: self._run(self._finish))
        self.plot = widgets.HTML(layout=widgets.Layout(width="460px", padding="0 8px"))
        self.recommended = widgets.HTML(layout=widgets.Layout(padding="0 8px", flex="1"))
        self.finished = widgets.HTML()
        controls = [self.buttons["left"], self.buttons["same"], self.buttons["right"],
                    self.undo_button, self.finish_button]
        super().__init__([
            self.progress,
            widgets.HBox([self.left, self.right], layout=widgets.Layout(align_items="flex-start")),
            widgets.HBox(controls, layout=widgets.Layout(margin="6px 0")),
            self.status,
            widgets.HBox([self.plot, self.recommended], layout=widgets.Layout(align_items="flex-start")),
            self.finished,
        ])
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
            raise ValueError(f"this view shows query {self.shown_query}, but the session has moved on to "
                             f"query {now} (answered elsewhere, e.g. in another widget): nothing was "
                             f"{what}. The view now shows the current pair.")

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
            self.status.value = (f'<span style="color:{_OK}">all queries answered: press Finish '
                                 "(or Undo)</span>")
        else:
            self.status.value = f'<span style="color:{_OK}">ready: which tree would you rather use?</span>'

    def _refresh(self) -> None:
        s = self.session
        self.shown_query = s.t + 1
        if s.done:
            self.progress.value = (f"<h3 style='margin:4px 0'>All {s.n_queries} queries answered</h3>"
                                   "Press <b>Finish</b> to export the recommended tree, or <b>Undo</b>.")
            self.left.value = self.right.value = ""
        else:
            self.progress.value = (f"<h3 style='margin:4px 0'>Query {s.t + 1} of {s.n_queries}</h3>"
                                   f"Which policy for {html.escape(s.env_id)} would you rather use? "
                                   "Features: larger is better.")
            (left, right), (f_left, f_right) = s.pair, s.pair_features
            self.left.value = _titled(left, s.env_id, "Left") + feature_table(f_left, self.names, f_right)
            self.right.value = _titled(right, s.env_id, "Right") + feature_table(f_right, self.names, f_left)
        self.belief = belief(s.state, s.pair_index)
        self.plot.value = belief_html(self.belief, self.names, s.done)
        score = "" if self.belief is None else (
            f'<div style="font-size:13px">expected normalised score {self.belief.score:.2f} '
            "(1 = the best tree of the current front for what you value)</div>")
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
        self.finished.value = (f"<b>Recommendation after {self.session.t} answers</b> exported to "
                               f"<code>{html.escape(str(json_path))}</code> and "
                               f"<code>{html.escape(str(py_path))}</code>"
                               + _titled(self.session.recommendation(), self.session.env_id, ""))
        self.finish_count += 1
        if self.finish_count == 1 and self.on_finish is not None:
            self.on_finish(self.session)


def _speculated_states(session: LabelingSession) -> list[PastelState]:
    """The next states the session's speculation has computed so far ([] when it keeps none)."""
    results = getattr(getattr(session, "_speculation", None), "_results", None)
    return list(dict(results).values()) if results else []


def comparison_widget(session: LabelingSession, background: bool = True,
                      on_finish: Callable[[LabelingSession], object] | None = None) -> ComparisonWidget:
    """Return the ipywidgets view of `session` (an `ipywidgets.VBox`); see `ComparisonWidget`."""
    return ComparisonWidget(session, background=background, on_finish=on_finish)
