"""Chromium through Playwright for the dashboard tests: launch arguments, logging in, screenshots."""

from __future__ import annotations

import os
from pathlib import Path

from carewatch.bench.dashboard_site import CHROMIUM, PASSWORD
from carewatch.bench.dashboard_site import CHROMIUM_ARGS as ARGS

__all__ = ["ARGS", "CHROMIUM", "PASSWORD"]
SHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
DOC_IMAGES = Path(__file__).resolve().parents[2] / "docs" / "img"


def shot(page, name: str, full_page: bool = True) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=full_page)


def doc_shot(page, name: str, top: str | None = None) -> None:
    """A screenshot of the viewport that docs/ embeds: into artifacts/, and into docs/img/ with CAREWATCH_DOCS_SCREENSHOTS=1.

    ``top`` is a selector scrolled to the top of the viewport first (the banner would otherwise fill the picture).
    """
    if top is not None:
        page.locator(top).first.evaluate("e => e.scrollIntoView({block: 'start'})")
    shot(page, name, full_page=False)
    if os.environ.get("CAREWATCH_DOCS_SCREENSHOTS") == "1":
        page.screenshot(path=str(DOC_IMAGES / f"{name}.png"), full_page=False)


def login(page, base: str, username: str, password: str = PASSWORD) -> None:
    page.goto(base + "/")
    page.fill("#username", username)
    page.fill("#password", password)
    page.click("form button[type=submit]")
    page.wait_for_selector("main[data-ready]", timeout=20000)


AXE = Path(__file__).resolve().parents[2] / "node_modules" / "axe-core" / "axe.min.js"
AXE_TAGS = ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa", "wcag22aa", "best-practice"]


def axe_violations(page) -> list[str]:
    """axe-core's WCAG 2.2 AA and best-practice violations on the page as it is, one line per rule."""
    if not AXE.exists():  # a missing scanner is a failure, not a skip: the scan is the test
        raise AssertionError(f"{AXE} is missing: ./scripts/setup.sh installs it (npm ci)")
    page.evaluate(AXE.read_text())  # not a <script> tag: the dashboard's CSP rightly forbids inline scripts
    found = page.evaluate(
        "async tags => (await axe.run(document, { runOnly: { type: 'tag', values: tags } })).violations", AXE_TAGS
    )
    return [
        f"{v['id']} ({v['impact']}, {len(v['nodes'])} elements, e.g. {[n['target'] for n in v['nodes'][:3]]}): "
        f"{v['help']} — {v['nodes'][0]['failureSummary']}"
        for v in found
    ]
