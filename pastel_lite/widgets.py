"""The labelling view: core ipywidgets around a `LabelingSession` (no custom JavaScript).

Answer buttons run the session's next step on a background thread so the kernel keeps
receiving clicks; a click that arrives while a step runs is ignored, never queued.
"""

from __future__ import annotations

import html
import io
import re
import threading
from typing import Callable

import ipywidgets as widgets
import numpy as np
from matplotlib.figure import Figure

from pastel_lite.pastel import PastelState, weights
from pastel_lite.features import FEATURE_NAMES
from pastel_lite.render import tree_svg
from pastel_lite.session import LabelingSession
from pastel_lite.trees import Tree, depth, n_leaves

BUTTONS = {"left": "Left is better", "right": "Right is better", "same": "About the same"}
_BAR = "#4c72b0"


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


def fit_svg(svg: str, max_height: int) -> str:
    """Make Graphviz SVG shrink to its container and to `max_height` px, never grow past its size."""
    def style(m: re.Match) -> str:
        w, h = float(m[1]), float(m[2])
        return (f'<svg style="width:{w:.0f}pt;max-width:100%;height:auto;'
                f'max-height:{min(max_height, 1.34 * h):.0f}px"')
    return re.sub(r'^<svg width="([\d.]+)pt" height="([\d.]+)pt"', style, svg, count=1)


def _tree_html(tree: Tree, env_id: str, caption: str, max_height: int = 320) -> str:
    svg = fit_svg(tree_svg(tree, env_id=env_id), max_height)
    return (f'<div style="font-weight:bold">{html.escape(caption)} '
            f'<span style="font-weight:normal;color:#666">(depth {depth(tree)}, {n_leaves(tree)} leaves)</span></div>'
            f'<div style="text-align:center;min-height:60px">{svg}</div>')


def weight_shares(thetas: np.ndarray) -> np.ndarray:
    """Return each row of `thetas` (n, d) divided by its sum of absolute weights (zero rows stay 0)."""
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    total = np.abs(thetas).sum(axis=1, keepdims=True)
    return np.divide(thetas, total, out=np.zeros_like(thetas), where=total > 0)


def estimates_png(estimates: np.ndarray, names: tuple[str, ...], posterior: np.ndarray | None = None) -> bytes:
    """PNG bar chart of what PASTEL believes: each estimate's share of weight per feature (dots),
    their mean ± spread (bars) and, if given, the posterior mean `posterior` (d,) (diamonds)."""
    shares = weight_shares(estimates)
    fig = Figure(figsize=(4.2, 2.6), dpi=100)
    ax = fig.add_subplot()
    x = np.arange(len(names))
    ax.bar(x, shares.mean(axis=0), yerr=shares.std(axis=0), color=_BAR, alpha=0.7, capsize=4,
           label="estimates: mean ± spread")
    ax.plot(np.repeat(x, len(shares)), shares.T.ravel(), "k.", ms=3, alpha=0.5, label="estimates")
    if posterior is not None:
        ax.plot(x, weight_shares(posterior)[0], "D", color="#c0392b", ms=6, label="posterior (asks, recommends)")
    ax.axhline(0, color="gray", lw=0.8)
    ax.set_xticks(x, [n.replace("_", " ") for n in names], fontsize=8)
    ax.set_ylabel("share of weight", fontsize=8)
    ax.set_title("what PASTEL thinks you value", fontsize=9)
    ax.legend(fontsize=7, loc="best", framealpha=0.8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


class ComparisonWidget(widgets.VBox):
    """The labelling view of `session`: the pair, answer buttons, estimates and recommendation.

    `background=False` runs each step on the caller's thread (simple to script; no busy window).
    """

    def __init__(self, session: LabelingSession, background: bool = True) -> None:
        self.session = session
        self.background = background
        self.ignored = 0
        """Clicks that arrived while busy and were dropped."""
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.names = FEATURE_NAMES[session.env_id]
        self.progress = widgets.HTML()
        self.status = widgets.HTML()
        self.left = widgets.HTML(layout=widgets.Layout(width="50%", padding="0 8px"))
        self.right = widgets.HTML(layout=widgets.Layout(width="50%", padding="0 8px"))
        self.buttons = {c: widgets.Button(description=d, button_style="primary" if c != "same" else "",
                                          layout=widgets.Layout(width="150px"))
                        for c, d in BUTTONS.items()}
        self.undo_button = widgets.Button(description="Undo", icon="undo", layout=widgets.Layout(width="90px"))
        self.finish_button = widgets.Button(description="Finish", button_style="success",
                                            icon="check", layout=widgets.Layout(width="110px"))
        for choice, button in self.buttons.items():
            button.on_click(lambda _, c=choice: self._run(lambda: session.answer(c)))
        self.undo_button.on_click(lambda _: self._run(session.undo))
        self.finish_button.on_click(lambda _: self._run(self._finish))
        self.plot = widgets.Image(format="png", layout=widgets.Layout(width="420px", height="260px"))
        self.recommended = widgets.HTML(layout=widgets.Layout(padding="0 8px"))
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
            error = f'<span style="color:#b00">{html.escape(str(exc))}</span>'
        try:
            self._refresh()
        finally:
            self._set_busy(False, error)
            self._lock.release()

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
        if busy:
            self.status.value = '<span style="color:#a60">&#9203; computing the next pair&hellip;</span>'
        else:
            self.status.value = error or '<span style="color:#080">ready: which tree would you rather use?</span>'

    def _refresh(self) -> None:
        s = self.session
        if s.done:
            self.progress.value = (f"<h3 style='margin:4px 0'>All {s.n_queries} queries answered</h3>"
                                   "Press <b>Finish</b> to export the recommended tree, or <b>Undo</b>.")
            self.left.value = self.right.value = ""
        else:
            self.progress.value = (f"<h3 style='margin:4px 0'>Query {s.t + 1} of {s.n_queries}</h3>"
                                   f"Which policy for {html.escape(s.env_id)} would you rather use? "
                                   "Features: larger is better.")
            (left, right), (f_left, f_right) = s.pair, s.pair_features
            self.left.value = _tree_html(left, s.env_id, "Left") + feature_table(f_left, self.names, f_right)
            self.right.value = _tree_html(right, s.env_id, "Right") + feature_table(f_right, self.names, f_left)
        self.plot.value = estimates_png(s.state.estimates, self.names, _posterior_mean(s.state))
        self.recommended.value = _tree_html(s.recommendation(), s.env_id, "Recommended now")

    def _finish(self) -> None:
        json_path, py_path = self.session.export()
        self.finished.value = (f"<b>Recommendation after {self.session.t} answers</b> exported to "
                               f"<code>{html.escape(str(json_path))}</code> and "
                               f"<code>{html.escape(str(py_path))}</code>"
                               + _tree_html(self.session.recommendation(), self.session.env_id, ""))


def _posterior_mean(state: PastelState) -> np.ndarray | None:
    """The posterior mean direction (d,), or None if the run keeps no particle posterior."""
    return None if state.particles is None else weights(state) @ state.particles.directions


def comparison_widget(session: LabelingSession, background: bool = True) -> ComparisonWidget:
    """Return the ipywidgets view of `session` (an `ipywidgets.VBox`); see `ComparisonWidget`."""
    return ComparisonWidget(session, background=background)
