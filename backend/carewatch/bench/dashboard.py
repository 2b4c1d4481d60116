"""``carewatch bench dashboard``: render times of the caregiver dashboard in real Chromium.

A seeded site (20 patients, two with a week of analysis results; see
``dashboard_site``) behind a real uvicorn, its boards kept live, and Debian's
chromium through Playwright.  Each figure is measured ``runs`` times and the
best, median and worst are printed against the budget of docs/dashboard.md:

- overview of 20 patients, from the login answer to every tile and sparkline
  drawn (the page's own ``carewatchTiming`` / ``data-ready-at`` marks);
- a patient's week opened from the overview (plotly.js already loaded);
- the same page in a new tab (plotly.js parsed again, from the warm HTTP cache);
- the same page in a fresh browser profile, logged in by API request (nothing
  cached: the app and plotly.js fetched over HTTP and parsed first).

"Render" is the page's own measure (``main[data-render-ms]``: navigation to
the last chart drawn); "wall" adds Playwright's polling.  The machine's load
average is printed with them, since other work on the cores moves the figures.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from carewatch.bench.dashboard_site import CHROMIUM, CHROMIUM_ARGS, PASSWORD, LiveBoards, Server, migrated_sqlite, seed
from carewatch.errors import InputError
from carewatch.store.db import Database

OVERVIEW_BUDGET_MS = 1000.0
PATIENT_WEEK_BUDGET_MS = 2000.0
READY = "main[data-ready='1']"
CHART_READY = "main[data-ready='1'] #speed-chart[data-ready='1']"


@dataclass(frozen=True)
class Timing:
    """One measured figure: every run's milliseconds and the budget it is held to."""

    what: str
    budget_ms: float | None  # None: reported, not held to a budget
    runs_ms: tuple[float, ...]

    @property
    def best_ms(self) -> float:
        return min(self.runs_ms)

    @property
    def median_ms(self) -> float:
        return statistics.median(self.runs_ms)

    @property
    def worst_ms(self) -> float:
        return max(self.runs_ms)

    @property
    def within_budget(self) -> bool | None:
        """The median within budget: one slow run on shared cores is noise, most runs slow is not."""
        return None if self.budget_ms is None else self.median_ms <= self.budget_ms


@dataclass(frozen=True)
class DashboardBench:
    timings: tuple[Timing, ...]
    login_request_ms: tuple[float, ...]
    load_average: tuple[float, float, float]

    def markdown(self) -> str:
        rows = [
            "| What | Budget | Best | Median | Worst | Within budget |",
            "|---|---|---|---|---|---|",
        ]
        for t in self.timings:
            budget = "—" if t.budget_ms is None else f"≤ {t.budget_ms:.0f} ms"
            verdict = {None: "—", True: "yes", False: "**no**"}[t.within_budget]
            rows.append(
                f"| {t.what} | {budget} | {t.best_ms:.0f} ms | {t.median_ms:.0f} ms | {t.worst_ms:.0f} ms | {verdict} |"
            )
        login = ", ".join(f"{ms:.0f}" for ms in self.login_request_ms)
        load = " / ".join(f"{x:.1f}" for x in self.load_average)
        runs = len(self.timings[0].runs_ms)
        return (
            "\n".join(rows)
            + f"\n\n{runs} runs each; the login request itself (Argon2id): {login} ms; "
            + f"load average at the start (1 / 5 / 15 min): {load}."
        )

    def figures(self) -> dict:
        return {
            "timings": [
                {
                    "what": t.what,
                    "budget_ms": t.budget_ms,
                    "runs_ms": [round(ms, 1) for ms in t.runs_ms],
                    "within_budget": t.within_budget,
                }
                for t in self.timings
            ],
            "login_request_ms": [round(ms, 1) for ms in self.login_request_ms],
            "load_average": list(self.load_average),
        }


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _login(page, base: str) -> dict:
    page.goto(base + "/")
    page.wait_for_selector("#username")
    page.fill("#username", "nurse")
    page.fill("#password", PASSWORD)
    page.press("#password", "Enter")
    page.wait_for_selector(READY, timeout=30000)
    return page.evaluate(
        "({login: window.carewatchTiming, ready: Number(document.querySelector('main').dataset.readyAt)})"
    )


def _wait_for_plotly(page, timeout_s: float = 30.0) -> None:
    """Until the overview has loaded plotly.js (polled with evaluate: the CSP forbids wait_for_function's eval)."""
    deadline = time.monotonic() + timeout_s
    while not page.evaluate("window.Plotly !== undefined"):
        if time.monotonic() > deadline:
            raise RuntimeError("plotly.js did not load on the overview")
        time.sleep(0.05)


def _render_ms(page) -> float:
    return float(page.get_attribute("main", "data-render-ms"))


def run_dashboard_bench(
    *, runs: int = 3, chromium: str = CHROMIUM, progress: Callable[[str], None] = _log
) -> DashboardBench:
    """Seed a site, serve it, and time the overview and a patient's week ``runs`` times each."""
    if runs < 1:
        raise InputError("runs must be at least 1", field="--runs")
    if not Path(chromium).exists():
        raise InputError(f"{chromium} not found: install Chromium or give --chromium PATH", field="--chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise InputError(
            "Playwright is not installed: pip install -e '.[test]' (./scripts/setup.sh does)", field="playwright"
        ) from exc
    load = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="carewatch-bench-dashboard-") as tmp:
        progress("seeding 20 patients (two with a week of results)…")
        url = migrated_sqlite(Path(tmp))
        seeded = seed(url)
        db = Database(url)
        progress("starting the API under uvicorn…")
        server = Server(Path(tmp), url)
        try:
            with LiveBoards(db, seeded.device_ids), sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
                try:
                    return _measure(browser, server.base, seeded.patient_ids[0], runs, load, progress)
                finally:
                    browser.close()
        finally:
            server.stop()
            db.dispose()


def _open_week(page, url: str) -> tuple[float, float]:
    """Open a patient's week; its render time (the page's own measure) and wall clock time, ms."""
    t0 = time.perf_counter()
    page.goto(url)
    page.wait_for_selector(CHART_READY, timeout=30000)
    return _render_ms(page), (time.perf_counter() - t0) * 1000


def _desktop_context(browser):
    """A fresh browser context (no cookies, no cache) at the nurse's desktop size."""
    return browser.new_context(viewport={"width": 1366, "height": 900}, locale="en-GB")


def _measure(browser, base: str, patient_id: int, runs: int, load, progress) -> DashboardBench:
    overview: list[float] = []
    login_ms: list[float] = []
    warm: list[tuple[float, float]] = []
    new_tab: list[tuple[float, float]] = []
    fresh: list[tuple[float, float]] = []
    week = f"{base}/#/patients/{patient_id}?range=week"
    for run in range(1, runs + 1):
        progress(f"run {run}/{runs}: overview after login, patient week warm, in a new tab, in a fresh browser…")
        context = _desktop_context(browser)
        page = context.new_page()
        timing = _login(page, base)
        overview.append(timing["ready"] - timing["login"]["loginResponse"])
        login_ms.append(timing["login"]["loginResponse"] - timing["login"]["loginSubmit"])
        _wait_for_plotly(page)
        warm.append(_open_week(page, week))
        new_tab.append(_open_week(context.new_page(), week))  # none of the first tab's scripts
        context.close()
        context = _desktop_context(browser)
        answer = context.request.post(
            f"{base}/api/v1/auth/login", data={"username": "nurse", "password": PASSWORD}, headers={"Origin": base}
        )
        if not answer.ok:
            raise RuntimeError(f"login by API request failed: HTTP {answer.status} {answer.text()[:200]}")
        fresh.append(_open_week(context.new_page(), week))
        context.close()

    def render(pairs):
        return tuple(r for r, _ in pairs)

    def wall(pairs):
        return tuple(w for _, w in pairs)

    return DashboardBench(
        timings=(
            Timing("Overview of 20 patients, login answer → all tiles drawn", OVERVIEW_BUDGET_MS, tuple(overview)),
            Timing("Patient week opened from the overview (render)", PATIENT_WEEK_BUDGET_MS, render(warm)),
            Timing("Patient week in a new tab (render)", PATIENT_WEEK_BUDGET_MS, render(new_tab)),
            Timing("Patient week in a fresh browser, nothing cached (render)", PATIENT_WEEK_BUDGET_MS, render(fresh)),
            Timing("Patient week from the overview, wall clock (with Playwright's polling)", None, wall(warm)),
            Timing(
                "Patient week in a new tab, wall clock (page load, app and plotly.js included)", None, wall(new_tab)
            ),
            Timing("Patient week in a fresh browser, wall clock (everything fetched)", None, wall(fresh)),
        ),
        login_request_ms=tuple(login_ms),
        load_average=(load[0], load[1], load[2]),
    )
