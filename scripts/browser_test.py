"""Drive notebook 07's labelling widget in headless Chromium (run by scripts/test_browser.sh).

Opens the notebook in a running JupyterLab, runs all cells, clicks "Left is better" three
times and "Undo" once, checks that the session log holds two answers, saves a screenshot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from playwright.sync_api import Page, expect, sync_playwright

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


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
            raise SystemExit(f"JupyterLab did not answer at {url} within {timeout:.0f} s")
        time.sleep(0.5)


def run_all(page: Page, attempts: int = 3) -> None:
    """Run > Run All Cells once the kernel is idle; retry if no cell starts (kernel not connected yet)."""
    started = page.locator(".jp-InputPrompt", has_text="[1]").or_(page.locator(".jp-InputPrompt", has_text="[*]"))
    for _ in range(attempts):
        expect(page.get_by_text("Python 3 (ipykernel) | Idle")).to_be_visible()
        page.locator(".lm-MenuBar-item", has_text="Run").first.click()
        page.locator(".lm-Menu-item[data-command='runmenu:run-all']").click()
        try:
            expect(started.first).to_be_visible(timeout=20_000)
            return
        except AssertionError:
            print("browser test: no cell started after Run All Cells; retrying", file=sys.stderr)
    raise SystemExit(f"browser test: Run All Cells started no cell in {attempts} attempts")


def answers_in(log: Path) -> int:
    """Number of answer lines in the session log."""
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    return sum(r.get("type") == "answer" for r in lines)


def main() -> None:
    """Run the click-through; exit non-zero with a message on any failure."""
    ap = argparse.ArgumentParser(description=__doc__)
    for name in ("url", "token", "notebook", "log", "chromium", "profile", "screenshot"):
        ap.add_argument(f"--{name}", required=True)
    args = ap.parse_args()
    log, shot = Path(args.log), Path(args.screenshot)
    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            args.profile, executable_path=args.chromium, headless=True, args=FLAGS,
            viewport={"width": 1400, "height": 1300})
        page = context.pages[0] if context.pages else context.new_page()
        page.set_default_timeout(120_000)
        expect.set_options(timeout=120_000)  # a loaded machine can take a while to import and step
        wait_for_server(args.url, args.token, page)
        page.goto(f"{args.url}/lab/tree/{args.notebook}?token={args.token}")
        page.locator(".jp-Notebook").first.wait_for()
        run_all(page)

        left = page.get_by_role("button", name="Left is better")
        progress = page.locator("h3", has_text="Query")
        expect(progress).to_contain_text("Query 1 of")
        for t in (2, 3, 4):  # each click waits for the button to be enabled again (not busy)
            left.click()
            expect(progress).to_contain_text(f"Query {t} of")
        page.get_by_role("button", name="Undo").click()
        expect(progress).to_contain_text("Query 3 of")
        expect(page.get_by_text("ready: which tree")).to_be_visible()
        expect(page.locator(".jp-Notebook-ExecutionIndicator[data-status='idle']")).to_have_count(1)

        n = answers_in(log)
        widget = page.locator(".jp-OutputArea-output", has=progress).first
        widget.scroll_into_view_if_needed()
        shot.parent.mkdir(parents=True, exist_ok=True)
        widget.screenshot(path=str(shot))
        errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
        stderr = [e.inner_text()[:300] for e in errors.all()]
        context.close()
    if n != 2:
        sys.exit(f"browser test: expected 2 answers in {log} after 3 clicks and an undo, found {n}")
    if stderr:
        print("browser test: the notebook wrote to stderr:\n" + "\n".join(stderr), file=sys.stderr)
    print(f"browser test: ok, {n} answers logged, screenshot {shot}")


if __name__ == "__main__":
    main()
