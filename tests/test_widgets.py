"""The labelling widget, driven through its real buttons with `Button.click()`."""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path

import ipywidgets as widgets
import numpy as np
import pytest

from pastel_lite.envs import POTHOLE
from pastel_lite.pastel import PastelConfig
from pastel_lite.session import LabelingSession
from pastel_lite.widgets import BUTTONS, ComparisonWidget, _posterior_mean, comparison_widget, estimates_png
from pastel_lite.widgets import feature_table, fit_svg, weight_shares

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=3)


def choices(path: Path) -> list[str]:
    return [json.loads(line)["choice"] for line in path.read_text().splitlines()[1:]]


@pytest.fixture
def session(tmp_path: Path) -> LabelingSession:
    return LabelingSession(POTHOLE, tmp_path / "w.jsonl", seed=1, config=CONFIG)


def test_the_plot_shows_shares_of_weight_and_the_posterior(session: LabelingSession) -> None:
    shares = weight_shares(np.array([[1.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [-1.0, 1.0, 0.0, 2.0]]))
    assert np.allclose(shares, [[0.25, 0.75, 0, 0], [0, 0, 0, 0], [-0.25, 0.25, 0, 0.5]])
    session.answer("left")
    mean = _posterior_mean(session.state)
    assert mean.shape == (4,) and np.isclose(mean.sum(), 1.0) and (mean >= 0).all()
    without = estimates_png(session.state.estimates, ("a", "b", "c", "d"))
    with_posterior = estimates_png(session.state.estimates, ("a", "b", "c", "d"), mean)
    assert without[:8] == with_posterior[:8] == b"\x89PNG\r\n\x1a\n" and without != with_posterior
    paper = dataclasses.replace(CONFIG, selection="cosine", recommendation="vote")
    assert _posterior_mean(LabelingSession(POTHOLE, session.log_path.with_name("p.jsonl"), seed=1,
                                           config=paper).state) is None


def test_layout_shows_the_pair_progress_and_buttons(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    assert isinstance(view, widgets.VBox)
    assert [b.description for b in view.all_buttons] == [*BUTTONS.values(), "Undo", "Finish"]
    assert "Query 1 of 3" in view.progress.value
    assert view.left.value.count("<svg") == 1 and view.right.value.count("<svg") == 1
    assert view.plot.value[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in view.recommended.value and "ready" in view.status.value
    assert view.undo_button.disabled and not view.buttons["left"].disabled


def test_feature_table_bolds_the_better_value() -> None:
    html = feature_table(np.array([0.9, 0.2]), ("return", "simplicity"), np.array([0.5, 0.5]))
    assert html.count("font-weight:bold") == 1 and "0.900" in html and "width:90px" in html


def test_fit_svg_lets_graphviz_output_shrink_but_not_grow() -> None:
    svg = '<svg width="144pt" height="127pt"\n viewBox="0.00 0.00 144.00 127.00"><g/></svg>'
    assert fit_svg(svg, 300) == ('<svg style="width:144pt;max-width:100%;height:auto;max-height:170px"'
                                 '\n viewBox="0.00 0.00 144.00 127.00"><g/></svg>')
    assert "max-height:100px" in fit_svg(svg, 100)


def test_clicks_drive_the_session_and_the_log(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    first_pair = session.pair_index
    view.buttons["left"].click()
    view.buttons["right"].click()
    assert "Query 3 of 3" in view.progress.value and choices(session.log_path) == ["left", "right"]
    view.undo_button.click()
    assert session.t == 1 and choices(session.log_path) == ["left"]
    view.undo_button.click()
    assert session.pair_index == first_pair and view.undo_button.disabled
    for button in ("same", "left", "right"):
        view.buttons[button].click()
    assert session.done and choices(session.log_path) == ["same", "left", "right"]
    assert all(view.buttons[c].disabled for c in BUTTONS) and "All 3 queries answered" in view.progress.value
    resumed = LabelingSession.resume(session.log_path)
    assert np.array_equal(resumed.state.estimates, session.state.estimates)


def test_clicks_while_busy_are_ignored_not_queued(session: LabelingSession, monkeypatch) -> None:
    view = ComparisonWidget(session, background=True)
    release = threading.Event()
    answer = session.answer

    def slow_answer(choice: str) -> None:
        release.wait(10)
        answer(choice)

    monkeypatch.setattr(session, "answer", slow_answer)
    view.buttons["left"].click()
    assert view.busy and all(b.disabled for b in view.all_buttons)
    assert "computing the next pair" in view.status.value
    view.buttons["left"].click()
    view.buttons["right"].click()
    view.undo_button.click()
    release.set()
    view.wait(30)
    assert not view.busy and view.ignored == 3
    assert session.t == 1 and choices(session.log_path) == ["left"]
    assert not view.buttons["left"].disabled and "ready" in view.status.value


def test_an_error_is_shown_and_the_view_stays_usable(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    view.undo_button.click()  # .click() fires even on a disabled button
    assert "nothing to undo" in view.status.value and not view.busy
    view.buttons["left"].click()
    assert session.t == 1 and "ready" in view.status.value


def test_finish_exports_next_to_the_log(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    view.buttons["right"].click()
    view.finish_button.click()
    stem = session.log_path.with_suffix("")
    assert f"{stem.name}.tree.json" in view.finished.value and f"{stem.name}_policy.py" in view.finished.value
    assert (stem.parent / f"{stem.name}.tree.json").is_file()
    assert "<svg" in view.finished.value
