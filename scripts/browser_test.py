"""Drive notebook 09's labelling widget in headless Chromium (run by scripts/test_browser.sh).

In a running JupyterLab: Run All, check the behaviour pictures are shown (img elements with a
non-zero natural size) and that tree labels are at least 10 px high (a depth-6 tree drawn as the
widget draws it, in a cell this script appends to the scratch copy, and the widget's own trees);
answer 10 pairs by clicking, Undo once, Finish (the on_finish results appear), restart the kernel
and Run All again: the session must resume at the same query with the same pair. Saves
screenshots of the widget before and after the restart and of the depth-6 tree.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

from playwright.sync_api import Locator, Page, expect, sync_playwright

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ANSWERS = 10
MIN_TEXT_PX = 10.0
DEEP_CELL = """# Added by scripts/browser_test.py: a depth-6 tree drawn as the widget draws it.
from pastel_lite.trees import Leaf, Split
deep = Leaf(0)
for k in range(6):
    deep = Split(0, 45.0 - 5 * k, deep, Leaf(k % 3))
display(HTML('<div id="deep-tree">' + tree_block(deep, ENV) + "</div>"))
"""


def fail(message: str) -> None:
    """Stop the test with `message` (exit status 1)."""
    sys.exit(f"browser test: {message}")


def add_deep_tree_cell(notebook: Path) -> None:
    """Append the depth-6 tree cell to the scratch copy of the notebook."""
    nb = json.loads(notebook.read_text())
    nb["cells"].append(
        {
            "cell_type": "code",
            "execution_count": None,
            "id": "browser-test-deep-tree",
            "metadata": {},
            "outputs": [],
            "source": DEEP_CELL.splitlines(keepends=True),
        }
    )
    notebook.write_text(json.dumps(nb, indent=1))


def wait_for_server(url: str, token: str, page: Page, timeout: float = 60.0) -> None:
    """Poll JupyterLab's API until it answers (the server may still be starting)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if page.request.get(f"{url}/api/status?token={token}").ok:
                return
        except Exception:
            pass
        if time.monotonic() > deadline:
            fail(f"JupyterLab did not answer at {url} within {timeout:.0f} s")
        time.sleep(0.5)


def menu(page: Page, top: str, command: str) -> None:
    """Click menu `top` (e.g. "Run"), then its item running `command`."""
    page.locator(".lm-MenuBar-item", has_text=top).first.click()
    page.locator(f".lm-Menu-item[data-command='{command}']").first.click()


def run_all(page: Page, attempts: int = 3) -> None:
    """Run > Run All Cells once the kernel is idle; retry if no cell starts (kernel not connected yet)."""
    prompt = page.locator(".jp-InputPrompt")
    started = prompt.filter(has_text="[1]").or_(prompt.filter(has_text="[*]"))
    for _ in range(attempts):
        expect(page.get_by_text("Python 3 (ipykernel) | Idle")).to_be_visible()
        menu(page, "Run", "runmenu:run-all")
        try:
            expect(started.first).to_be_visible(timeout=20_000)
            return
        except AssertionError:
            print("browser test: no cell started after Run All Cells; retrying", file=sys.stderr)
    fail(f"Run All Cells started no cell in {attempts} attempts")


def restart_and_run_all(page: Page) -> None:
    """Kernel > Restart Kernel and Run All Cells, accepting the dialog."""
    expect(page.locator(".jp-Notebook-ExecutionIndicator[data-status='idle']")).to_have_count(1)
    menu(page, "Kernel", "runmenu:restart-and-run-all")
    page.locator(".jp-Dialog .jp-mod-accept").click()


def answers_in(log: Path) -> int:
    """Number of answer lines in the session log."""
    lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    return sum(r.get("type") == "answer" for r in lines)


def shown_pair(page: Page) -> tuple[str, str]:
    """The text rules of the left and right tree the widget shows (hidden text included)."""
    texts = []
    for caption in ("Left", "Right"):
        column = page.locator(".widget-html-content", has_text=f"{caption} (depth").first
        texts.append(column.locator("pre").first.text_content() or "")
    return texts[0], texts[1]


def picture_sizes(scope: Locator) -> list[tuple[int, int]]:
    """Natural (width, height) of every behaviour picture in `scope`."""
    pictures = scope.locator("img[alt='what the tree does in one episode']")
    return [tuple(p.evaluate("img => [img.naturalWidth, img.naturalHeight]")) for p in pictures.all()]


def text_heights(scope: Locator) -> list[float]:
    """Rendered heights in px of the SVG `<text>` elements of the trees drawn in `scope`."""
    return [
        t.evaluate("el => el.getBoundingClientRect().height")
        for t in scope.locator("svg text").all()
        if t.is_visible()
    ]


def main() -> None:
    """Run the click-through; exit non-zero with a message on any failure."""
    ap = argparse.ArgumentParser(description=__doc__)
    for name in ("url", "token", "root", "notebook", "sessions", "chromium", "profile", "screenshots"):
        ap.add_argument(f"--{name}", required=True)
    args = ap.parse_args()
    sessions, shots = Path(args.sessions), Path(args.screenshots)
    shots.mkdir(parents=True, exist_ok=True)
    add_deep_tree_cell(Path(args.root) / args.notebook)
    start = time.monotonic()
    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            args.profile,
            executable_path=args.chromium,
            headless=True,
            args=FLAGS,
            viewport={"width": 1400, "height": 2200},
        )
        page = context.pages[0] if context.pages else context.new_page()
        page.set_default_timeout(120_000)
        expect.set_options(timeout=120_000)  # a loaded machine can take a while to import and step
        wait_for_server(args.url, args.token, page)
        page.goto(f"{args.url}/lab/tree/{args.notebook}?token={args.token}")
        page.locator(".jp-Notebook").first.wait_for()
        run_all(page)

        progress = page.locator("h3").filter(has_text=re.compile(r"Query \d+ of|queries answered"))
        expect(progress).to_contain_text("Query 1 of")
        expect(page.get_by_text("ready: which tree")).to_be_visible()
        widget = page.locator(".jp-OutputArea-output", has=progress).first
        sizes = picture_sizes(widget)
        if len(sizes) < 3 or min(min(s) for s in sizes) <= 0:
            fail(f"expected 3 behaviour pictures (pair and recommendation) with a size, got {sizes}")
        deep = page.locator("#deep-tree")
        deep.scroll_into_view_if_needed()
        deep_heights = text_heights(deep)
        deep.screenshot(path=str(shots / "labeling_deep_tree.png"))
        widget.scroll_into_view_if_needed()
        widget_heights = text_heights(widget.locator(".widget-html-content", has_text="(depth"))
        if not deep_heights or min(deep_heights) < MIN_TEXT_PX:
            fail(
                f"the depth-6 tree's labels must be >= {MIN_TEXT_PX} px high, got {sorted(deep_heights)[:3]}"
            )
        if not widget_heights or min(widget_heights) < MIN_TEXT_PX:
            fail(
                f"the widget's tree labels must be >= {MIN_TEXT_PX} px high, got {sorted(widget_heights)[:3]}"
            )

        buttons = [page.get_by_role("button", name=name) for name in ("Left is better", "Right is better")]
        for t in range(1, ANSWERS + 1):  # each click waits for the button to be enabled again (not busy)
            buttons[t % 2].click()
            expect(progress).to_contain_text(f"Query {t + 1} of" if t < ANSWERS else "queries answered")
        page.get_by_role("button", name="Undo").click()
        expect(progress).to_contain_text(f"Query {ANSWERS} of")
        expect(page.get_by_text("ready: which tree")).to_be_visible()
        query, pair = progress.inner_text(), shown_pair(page)
        page.get_by_role("button", name="Finish").click()
        expect(page.get_by_text(f"Recommendation after {ANSWERS - 1} answers")).to_be_visible()
        expect(page.get_by_text("The log replays to the same state: True")).to_be_visible()
        widget.scroll_into_view_if_needed()
        widget.screenshot(path=str(shots / "labeling_screenshot.png"))
        [log] = sessions.glob("*.jsonl")
        n = answers_in(log)

        widget.evaluate("el => el.setAttribute('data-before-restart', '1')")
        restart_and_run_all(page)
        expect(page.get_by_text("resumed ")).to_be_visible()
        expect(page.locator("[data-before-restart]")).to_have_count(0)  # the old view is gone
        expect(progress).to_contain_text(f"Query {ANSWERS} of")
        expect(page.get_by_text("ready: which tree")).to_be_visible()
        resumed_query, resumed_pair = progress.inner_text(), shown_pair(page)
        widget = page.locator(".jp-OutputArea-output", has=progress).first
        resumed_sizes = picture_sizes(widget)
        widget.scroll_into_view_if_needed()
        widget.screenshot(path=str(shots / "labeling_resumed.png"))
        errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
        stderr = [e.inner_text()[:300] for e in errors.all()]
        context.close()
    if n != ANSWERS - 1:
        fail(f"expected {ANSWERS - 1} answers in {log} after {ANSWERS} clicks and an undo, found {n}")
    if (resumed_query, resumed_pair) != (query, pair):
        fail(f"after the restart the widget shows {resumed_query!r} with another pair, not {query!r}")
    if len(resumed_sizes) < 3 or min(min(s) for s in resumed_sizes) <= 0:
        fail(f"after the restart, expected 3 behaviour pictures, got {resumed_sizes}")
    if stderr:
        print("browser test: the notebook wrote to stderr:\n" + "\n".join(stderr), file=sys.stderr)
    print(
        f"browser test: ok in {time.monotonic() - start:.0f} s: {n} answers logged, resumed at "
        f"{query!r} with the same pair; pictures {sizes[0][0]}x{sizes[0][1]} px; smallest tree label "
        f"{min(deep_heights):.1f} px (depth 6), {min(widget_heights):.1f} px (widget); "
        f"screenshots in {shots}"
    )


if __name__ == "__main__":
    main()
