"""The labelling widget, driven through its real buttons with `Button.click()`."""

from __future__ import annotations

import base64
import dataclasses
import json
import re
import threading
from pathlib import Path

import ipywidgets as widgets
import numpy as np
import pytest

from pastel_lite import belief_view, render, widgets as W
from pastel_lite.envs import POTHOLE
from pastel_lite.pastel import PastelConfig, recommend_tree, weights
from pastel_lite.posterior import answer_information, recommendation_confidence, share_quantiles
from pastel_lite.satisficing import best_probability, prefers, rules
from pastel_lite.session import LabelingSession
from pastel_lite.trees import Leaf, Split, Tree, depth, n_leaves
from pastel_lite.widgets import BUTTONS, ComparisonWidget, comparison_widget, feature_table, weight_shares

CONFIG = dataclasses.replace(PastelConfig.quick(), n_queries=3)
PNG = b"\x89PNG\r\n\x1a\n"


def choices(path: Path) -> list[str]:
    return [json.loads(line)["choice"] for line in path.read_text().splitlines()[1:]]


def pictures(markup: str) -> list[bytes]:
    """The PNGs of the `<img src="data:image/png;base64,...">` elements in `markup`."""
    return [base64.b64decode(data) for data in re.findall(r'src="data:image/png;base64,([^"]+)"', markup)]


def chain(levels: int) -> Tree:
    """A PotholeWorld tree `levels` deep with one split per level (levels + 1 leaves)."""
    tree: Tree = Leaf(levels % 3)
    for k in range(levels):
        tree = Split(0, 45.0 - 5 * k, tree, Leaf(k % 3))
    return tree


def full(levels: int, lo: float = 0.0, hi: float = 50.0) -> Tree:
    """A complete PotholeWorld tree `levels` deep (2**levels leaves)."""
    if levels == 0:
        return Leaf(int(lo) % 3)
    mid = (lo + hi) / 2
    return Split(0, mid, full(levels - 1, lo, mid), full(levels - 1, mid, hi))


@pytest.fixture
def session(tmp_path: Path) -> LabelingSession:
    return LabelingSession(POTHOLE, tmp_path / "w.jsonl", seed=1, config=CONFIG)


def test_layout_shows_the_pair_progress_and_buttons(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    assert isinstance(view, widgets.VBox)
    assert [b.description for b in view.all_buttons] == [*BUTTONS.values(), "Undo", "Finish"]
    assert "Query 1 of 3" in view.progress.value and view.shown_query == 1
    assert view.left.value.count("<svg") == 1 and view.right.value.count("<svg") == 1
    assert "What PASTEL thinks you value" in view.plot.value and "<svg" in view.plot.value
    assert "<svg" in view.recommended.value and "ready" in view.status.value
    assert view.undo_button.disabled and not view.buttons["left"].disabled


def test_behaviour_pictures_under_the_pair_and_the_recommendation(session: LabelingSession) -> None:
    view = comparison_widget(session, background=False)
    left, right = session.pair
    for markup, tree in (
        (view.left.value, left),
        (view.right.value, right),
        (view.recommended.value, session.recommendation()),
    ):
        [png] = pictures(markup)
        assert png[:8] == PNG and png == render.behaviour_png(tree, POTHOLE)
    assert pictures(view.left.value) != pictures(view.right.value)  # two different trees
    view.finish_button.click()
    assert [p[:8] for p in pictures(view.finished.value)] == [PNG]


def test_trees_are_drawn_at_natural_size_in_a_scrolling_box_with_rules_on_demand() -> None:
    small = W.tree_block(chain(6), POTHOLE)
    assert depth(chain(6)) == 6 and n_leaves(chain(6)) == 7
    svg = small[small.index("<svg") :]
    assert svg.startswith('<svg style="max-width:none;height:auto" width="') and 'pt"' in svg[:80]
    assert "overflow:auto" in small and "max-width:100%;height:auto" not in small
    assert small.index("<svg") < small.index("<details>")  # drawing first, rules folded
    assert "x &lt;= 45" in small or "x <= 45" in small
    big = W.tree_block(full(5), POTHOLE)
    assert n_leaves(full(5)) > W.TEXT_RULES_LEAVES
    assert "<details open><summary" in big and big.index("text rules") > big.index("drawing")
    assert W.natural_svg('<svg width="144pt" height="127pt"><g/></svg>') == (
        '<svg style="max-width:none;height:auto" width="144pt" height="127pt"><g/></svg>'
    )


def test_feature_table_bolds_the_better_value() -> None:
    html = feature_table(np.array([0.9, 0.2]), ("return", "simplicity"), np.array([0.5, 0.5]))
    assert html.count("font-weight:bold") == 1 and "0.900" in html and "width:90px" in html


def test_the_plot_shows_the_posterior_with_its_band_and_how_sure_it_is(session: LabelingSession) -> None:
    shares = weight_shares(np.array([[1.0, 3.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [-1.0, 1.0, 0.0, 2.0]]))
    assert np.allclose(shares, [[0.25, 0.75, 0, 0], [0, 0, 0, 0], [-0.25, 0.25, 0, 0.5]])
    session.answer("left")
    view = comparison_widget(session, background=False)
    state, b = session.state, view.belief
    w = weights(state)
    assert np.allclose(b.mean, w @ state.particles.directions) and np.isclose(b.mean.sum(), 1.0)
    assert np.array_equal(b.band, share_quantiles(state.particles, w, (0.1, 0.9)))
    assert (b.band[0] <= b.mean + 1e-12).all() and (b.mean <= b.band[1] + 1e-12).all()
    assert np.array_equal(b.estimates, weight_shares(state.estimates))
    front = list(state.front)
    index = front.index(recommend_tree(state)[0])
    lead = 1.0 / (1.0 + np.exp(-b.satisficer_odds))  # the session keeps satisficers (the default)
    assert 0.0 < lead < 0.5  # one answer: the weighers still lead
    confidence = recommendation_confidence(state.particles, w, state.F[front], index, W.TOL)
    rules_sure = best_probability(rules(4), state.rule_log_weights, state.F[front], index, W.TOL)
    assert np.isclose(b.confidence, (1 - lead) * confidence + lead * rules_sure)
    a, c = session.pair_index
    assert np.isclose(b.bits * np.log(2), _mixture_information(state, lead, a, c))
    without = dataclasses.replace(state, rule_log_weights=None)  # a run without the satisficer model
    nats = answer_information(state.particles, w, (state.F[a] - state.F[c])[None])[0]
    assert np.isclose(W.belief(without, (a, c)).bits * np.log(2), nats)
    assert W.belief(without, (a, c)).confidence == confidence
    assert f"{100 * b.confidence:.0f} %" in view.plot.value and f"{b.bits:.2f} bits" in view.plot.value
    assert view.plot.value.count("<circle") == 4 * len(state.estimates)  # grey dots: the estimates
    paper = dataclasses.replace(CONFIG, selection="cosine", recommendation="vote")
    other = LabelingSession(POTHOLE, session.log_path.with_name("p.jsonl"), seed=1, config=paper)
    assert W.belief(other.state, other.pair_index) is None
    assert "keeps no posterior" in comparison_widget(other, background=False).plot.value


def _mixture_information(state, lead: float, a: int, c: int) -> float:
    """The answer's mutual information (nats) with the person, hypothesis by hypothesis: the 512
    heaviest particles weighed `1 - lead`, every rule `lead`."""
    w = weights(state)
    top = np.argsort(-w, kind="stable")[:512]
    diff = state.F[a] - state.F[c]
    q_p = 1.0 / (1.0 + np.exp(-(state.particles.thetas[top] @ diff)))
    rule_set = rules(4)
    p = prefers(rule_set, state.F[a], state.F[c])
    q_r = np.select([p == 1.0, p == 0.0], [1 - rule_set.lapse, rule_set.lapse], 0.5)
    w_r = np.exp(state.rule_log_weights - state.rule_log_weights.max())
    q = np.concatenate([q_p, q_r])
    mass = np.concatenate([(1 - lead) * w[top] / w[top].sum(), lead * w_r / w_r.sum()])

    def entropy(x):
        x = np.clip(x, 1e-300, 1.0)
        y = np.clip(1.0 - x, 1e-300, 1.0)
        return -(x * np.log(x) + y * np.log(y))

    return float(entropy(mass @ q) - mass @ entropy(q))


def test_sure_enough_needs_both_confidence_and_little_information() -> None:
    z = np.zeros(4)
    sure = W.Belief(z, np.zeros((2, 4)), np.zeros((2, 4)), 1.0, W.SURE_CONFIDENCE, W.SURE_BITS / 2)
    assert sure.sure
    assert not dataclasses.replace(sure, confidence=W.SURE_CONFIDENCE - 0.01).sure
    assert not dataclasses.replace(sure, bits=W.SURE_BITS).sure
    assert dataclasses.replace(sure, bits=None).sure  # no question left to ask


def test_when_sure_the_view_says_so_and_highlights_finish(session: LabelingSession, monkeypatch) -> None:
    view = comparison_widget(session, background=False)
    assert not view.belief.sure and view.finish_button.button_style == ""
    assert "Sure enough" not in view.plot.value
    monkeypatch.setattr(belief_view, "SURE_CONFIDENCE", 0.0)  # the thresholds live where `sure` reads them
    monkeypatch.setattr(belief_view, "SURE_BITS", 100.0)
    view.buttons["left"].click()
    assert view.belief.sure and view.finish_button.button_style == "success"
    assert "Sure enough" in view.plot.value and not view.buttons["left"].disabled  # may go on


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
    session.close()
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


def test_a_failed_write_is_shown_and_the_pair_kept(session: LabelingSession, monkeypatch) -> None:
    view = comparison_widget(session, background=False)
    pair, left = session.pair_index, view.left.value

    def full_disk(choice: str, query: int | None = None) -> None:
        raise OSError(28, f"answer NOT saved: no space left on device (query {query})")

    monkeypatch.setattr(session, "answer", full_disk)
    view.buttons["right"].click()
    assert "answer NOT saved" in view.status.value and "(query 1)" in view.status.value
    assert session.t == 0 and session.pair_index == pair and view.left.value == left
    assert "Query 1 of 3" in view.progress.value and not view.buttons["right"].disabled


def test_a_stale_view_cannot_answer_a_pair_it_does_not_show(session: LabelingSession) -> None:
    first, second = comparison_widget(session, background=False), comparison_widget(session, background=False)
    first.buttons["left"].click()
    assert session.t == 1 and second.shown_query == 1
    second.buttons["right"].click()  # shows query 1, the session is at query 2
    assert "this view shows query 1" in second.status.value
    assert session.t == 1 and choices(session.log_path) == ["left"]
    assert second.shown_query == 2 and "Query 2 of 3" in second.progress.value  # now shows the pair
    first.undo_button.click()
    second.undo_button.click()  # stale again: must not undo an answer it never showed
    assert "this view shows query 2" in second.status.value and session.t == 0
    second.buttons["same"].click()
    assert choices(session.log_path) == ["same"]


def test_finish_exports_next_to_the_log_and_calls_on_finish_once(session: LabelingSession) -> None:
    calls = []
    view = comparison_widget(session, background=False, on_finish=calls.append)
    view.buttons["right"].click()
    view.finish_button.click()
    stem = session.log_path.with_suffix("")
    assert f"{stem.name}.tree.json" in view.finished.value and f"{stem.name}_policy.py" in view.finished.value
    assert (stem.parent / f"{stem.name}.tree.json").is_file()
    assert "<svg" in view.finished.value and calls == [session]
    view.buttons["left"].click()
    view.finish_button.click()  # exports again, the callback does not fire again
    assert calls == [session] and view.finish_count == 2 and "after 2 answers" in view.finished.value


def test_on_finish_fires_once_from_the_background_thread_too(session: LabelingSession) -> None:
    calls = []
    view = ComparisonWidget(session, background=True, on_finish=lambda s: calls.append(s.t))
    for _ in range(3):
        view.finish_button.click()
        view.wait(30)
    assert calls == [0] and view.finish_count == 3


def test_an_error_in_on_finish_is_shown(session: LabelingSession) -> None:
    def broken(_: LabelingSession) -> None:
        raise RuntimeError("the results cell failed")

    view = comparison_widget(session, background=False, on_finish=broken)
    view.finish_button.click()
    assert "the results cell failed" in view.status.value and not view.busy


def test_the_next_pairs_are_drawn_while_the_person_reads(tmp_path: Path) -> None:
    session = LabelingSession(POTHOLE, tmp_path / "s.jsonl", seed=2, config=CONFIG, speculate=True)
    view = comparison_widget(session, background=False)
    view.prefetching.join(60)
    assert not view.prefetching.is_alive()
    W.tree_block.cache_clear()  # only what the prefetch draws from now on counts
    W._BELIEFS.clear()
    view._prefetch(view._generation)  # the same work, on this thread: waits for all three answers
    before = W.tree_block.cache_info()
    view.buttons["same"].click()
    after = W.tree_block.cache_info()
    assert after.misses == before.misses and after.hits > before.hits  # nothing drawn after the click
    assert W.belief(session.state, session.pair_index) is view.belief
    session.speculate = False
