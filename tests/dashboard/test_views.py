"""The dashboard's views in a real browser (Debian's chromium through Playwright), issue 16.

Speed ranges (1 h, shift, 24 h, 7 d, custom) span what they say on an axis
labelled in the patient's time zone; falls and alerts are marked; a patient
without data reads "no data yet"; the phone layout fits 390 px; a relative
sees the day in plain words; the clinical report opens from the patient page;
axe-core finds no WCAG 2.2 AA violation on any page, light or dark, desktop or
phone.
One seeded SQLite database and one uvicorn for the module; tests wait for
conditions, never for wall-clock bounds.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime, timedelta
from zoneinfo import ZoneInfo

import httpx
import pytest
from sqlalchemy import select

from carewatch.bench.dashboard_site import PASSWORD, LiveBoards, Server, migrated_sqlite, seed
from carewatch.store.db import Database
from carewatch.windows.models import AnalysisWindow, DetectedEvent
from tests.support.browser import CHROMIUM, axe_violations, doc_shot, login, shot

pytestmark = pytest.mark.slow
playwright = pytest.importorskip("playwright.sync_api")
from playwright.sync_api import expect  # noqa: E402

if not os.path.exists(CHROMIUM):
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)

expect.set_options(timeout=15000)
FIRST_ANALYSIS = "No data yet — the first analysis arrives about 10 minutes after the board starts"
WALL = "%Y-%m-%d %H:%M:%S"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("views")
    url = migrated_sqlite(tmp)
    seeded = seed(url, n_patients=4, week_patients=1, day_hours=9)
    db = Database(url)
    patient = seeded.patient_ids[0]  # Europe/Berlin, a week of data
    fall_at = datetime.now(UTC) - timedelta(minutes=30)
    with db.write_session() as s:
        window = s.scalars(select(AnalysisWindow.id).where(AnalysisWindow.patient_id == patient).limit(1)).one()
        s.add(DetectedEvent(window_id=window, patient_id=patient, kind="fall", at=fall_at, details={"peak_g": 3.2}))
        s.commit()
    server = Server(tmp, url)
    with httpx.Client(base_url=server.base) as c:
        token = c.post("/api/v1/auth/token", json={"username": "admin", "password": PASSWORD}).json()["access_token"]
        auth = {"Authorization": f"Bearer {token}"}
        empty = c.post(
            "/api/v1/patients",
            json={"display_name": "Nora Newcomer", "room": "Room 9", "timezone": "Europe/Berlin"},
            headers=auth,
        ).json()["id"]
    yield {"base": server.base, "seeded": seeded, "db": db, "auth": auth, "empty": empty, "fall_at": fall_at}
    server.stop()
    db.dispose()


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport={"width": 1366, "height": 900}, locale="en-GB")
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    ctx.close()
    assert not errors, f"JavaScript errors: {errors}"


def speed_layout(page) -> dict:
    page.wait_for_selector("main[data-ready='1'] #speed-chart[data-ready='1']")
    return page.evaluate(
        "(() => { const c = document.getElementById('speed-chart'); return { range: c.layout.xaxis.range, title: c.layout.xaxis.title.text, traces: c.data.map(t => t.name) }; })()"
    )


def span_s(xrange) -> float:
    a, b = (datetime.strptime(x[:19], WALL) for x in xrange)
    return (b - a).total_seconds()


def test_speed_ranges_span_what_they_say_in_the_patients_zone(site, page):
    pid = site["seeded"].patient_ids[0]
    login(page, site["base"], "nurse")
    zone = ZoneInfo("Europe/Berlin")
    for kind, seconds in [("hour", 3600), ("shift", 8 * 3600), ("day", 86400), ("week", 7 * 86400)]:
        page.goto(f"{site['base']}/#/patients/{pid}?range={kind}")
        layout = speed_layout(page)
        assert layout["title"] == "time"  # the zone is named once per screen, by the zone note
        expect(page.locator("#zone-note")).to_contain_text("Times in Europe/Berlin (")
        assert span_s(layout["range"]) == seconds, (kind, layout["range"])
        end = datetime.strptime(layout["range"][1][:19], WALL).replace(tzinfo=zone)
        if kind == "shift":  # the current shift: it began at a site shift start and is still running
            start = datetime.strptime(layout["range"][0][:19], WALL).replace(tzinfo=zone)
            assert start.strftime("%H:%M") in {"07:00", "15:00", "23:00"}
            assert start <= datetime.now(UTC) < end
        else:  # ends now, in the patient's wall clock (not the browser's, which is UTC here)
            assert abs((end - datetime.now(UTC)).total_seconds()) < 180
        assert page.locator(f"button[data-range='{kind}'][aria-pressed='true']").count() == 1
    # the fall 30 minutes ago and the seeded alerts are marked on the week's chart
    assert "falls" in layout["traces"] and "alerts" in layout["traces"]
    fall = page.evaluate("document.getElementById('speed-chart').data.find(t => t.name === 'falls')")
    assert fall["x"] == [site["fall_at"].astimezone(zone).strftime(WALL)]
    assert fall["text"] == ["Fall detected"]
    doc_shot(page, "views-speed-week-marks", top="#h-speed")


def test_custom_range_and_one_bout(site, page):
    pid = site["seeded"].patient_ids[0]
    zone = ZoneInfo("Europe/Berlin")
    with httpx.Client(base_url=site["base"], headers=site["auth"]) as c:
        now = datetime.now(UTC)
        bouts = c.get(
            f"/api/v1/patients/{pid}/bouts",
            params={"start": (now - timedelta(hours=8)).isoformat(), "end": now.isoformat(), "limit": 5000},
        ).json()
        bouts = bouts["bouts"] if isinstance(bouts, dict) else bouts
        for b in bouts:  # a bout alone in its minutes, so a custom range holds exactly one
            a = datetime.fromisoformat(b["start_at"]).astimezone(zone).replace(second=0, microsecond=0)
            z = datetime.fromisoformat(b["end_at"]).astimezone(zone).replace(second=0, microsecond=0) + timedelta(
                minutes=1
            )
            got = c.get(f"/api/v1/patients/{pid}/bouts", params={"start": a.isoformat(), "end": z.isoformat()}).json()
            if len(got["bouts"] if isinstance(got, dict) else got) == 1:
                break
        else:
            pytest.fail("no isolated bout in the seed")
    login(page, site["base"], "nurse")
    page.goto(f"{site['base']}/#/patients/{pid}")
    speed_layout(page)
    page.click("button[data-range='custom']")
    page.fill("input[aria-label='From']", a.strftime("%Y-%m-%dT%H:%M"))
    page.fill("input[aria-label='To']", z.strftime("%Y-%m-%dT%H:%M"))
    page.click("#range-show")
    expect(page.locator("#speed-note")).to_contain_text("1 bout in range")
    layout = speed_layout(page)
    assert layout["range"][0][:16] == a.strftime("%Y-%m-%d %H:%M") and layout["range"][1][:16] == z.strftime(
        "%Y-%m-%d %H:%M"
    )


def test_a_patient_without_data_reads_no_data_yet(site, page):
    login(page, site["base"], "nurse")
    page.goto(f"{site['base']}/#/patients/{site['empty']}")
    page.wait_for_selector("main[data-ready='1']")
    expect(page.locator("#speed-chart")).to_contain_text(FIRST_ANALYSIS)
    expect(page.locator("#daily-chart")).to_contain_text(FIRST_ANALYSIS)
    heading = page.inner_text("h1")
    assert "Room 9" in heading and "Room Room" not in heading
    assert page.locator("#daily-chart .main-svg").count() == 0  # no empty −1…1 axes
    shot(page, "views-empty-patient")


def test_login_page_has_no_console_error(browser, site):
    ctx = browser.new_context()
    page = ctx.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(site["base"] + "/#/login")
    page.wait_for_selector("#username")
    page.wait_for_load_state("networkidle")
    ctx.close()
    assert errors == []


def test_relatives_page_in_plain_words(site, page):
    pid = site["seeded"].relative_patient_id
    login(page, site["base"], "relative")
    page.goto(f"{site['base']}/#/patients/{pid}")
    page.wait_for_selector("main[data-ready='1']")
    assert page.locator("#digest li").count() >= 1
    page.wait_for_selector("#week-chart[data-ready='1']")
    text = page.inner_text("main")
    assert "acceleration" not in text.lower() and "conf." not in text
    assert page.locator("#raw, #speed-chart, #trajectories").count() == 0
    doc_shot(page, "views-relative")


def test_report_link_opens_the_patients_report(site, page):
    pid = site["seeded"].patient_ids[0]
    login(page, site["base"], "nurse")
    page.goto(f"{site['base']}/#/patients/{pid}")
    page.wait_for_selector("main[data-ready='1']")
    name = page.inner_text("h1").split(" · ")[0]
    with page.expect_popup() as popup:
        page.click("#report-link")
    report = popup.value
    report.wait_for_load_state()
    assert name in report.inner_text("body")
    report.set_viewport_size({"width": 1366, "height": 900})
    doc_shot(report, "views-report")
    assert page.locator(".report-links a", has_text="PDF").get_attribute("href").endswith("format=pdf")


def test_phone_layout(site, browser):
    ctx = browser.new_context(viewport={"width": 390, "height": 844}, locale="en-GB", is_mobile=True, has_touch=True)
    page = ctx.new_page()
    seeded = site["seeded"]
    with LiveBoards(site["db"], seeded.device_ids):
        login(page, site["base"], "nurse")
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        top = page.locator("header.topbar").bounding_box()
        assert top["height"] < 80  # one row
        nav = page.locator("#nav")
        expect(nav).to_be_hidden()
        page.click("#menu-button")
        expect(nav).to_be_visible()
        page.locator("#nav a", has_text="Alerts").click()
        page.wait_for_selector("#alerts-table tbody tr[data-alert-id]")
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        ack = page.locator("#alerts-table tbody tr[data-alert-id] button", has_text="Acknowledge").first
        expect(ack).to_be_visible()
        box = ack.bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 390  # on the card, not behind a sideways scroll
        doc_shot(page, "views-phone-alerts")
        page.goto(f"{site['base']}/#/patients/{seeded.patient_ids[0]}")
        page.wait_for_selector("main[data-ready='1']")
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        assert page.locator("main details").count() >= 3
        doc_shot(page, "views-phone-patient", top="h1")
    ctx.close()


def test_print_and_dark_mode(site, browser):
    ctx = browser.new_context(viewport={"width": 1366, "height": 900}, locale="en-GB", color_scheme="dark")
    page = ctx.new_page()
    login(page, site["base"], "nurse")
    assert (
        page.evaluate("getComputedStyle(document.body).backgroundColor") == "rgb(18, 22, 28)"
    )  # --bg of the dark palette
    assert page.evaluate("getComputedStyle(document.body).color") == "rgb(230, 235, 241)"
    page.goto(f"{site['base']}/#/patients/{site['seeded'].patient_ids[0]}")
    page.wait_for_selector("main[data-ready='1'] #speed-chart[data-ready='1']")
    assert page.evaluate("document.getElementById('speed-chart')._fullLayout.plot_bgcolor") == "#1c222b"
    doc_shot(page, "views-dark-patient", top="#h-speed")
    page.emulate_media(media="print")
    for hidden in ["header.topbar", "#speed-chart .modebar-container", "button[data-range='day']", "#report-link"]:
        expect(page.locator(hidden).first).to_be_hidden()
    expect(page.locator("#speed-chart .main-svg").first).to_be_visible()
    ctx.close()


def scanned(page, where: str, *ready: str) -> list[str]:
    for selector in ready or ("main[data-ready='1']",):
        page.wait_for_selector(selector)
    page.wait_for_load_state("networkidle")
    return [f"{where}: {v}" for v in axe_violations(page)]


@pytest.mark.parametrize(
    ("scheme", "width", "height"), [("light", 1366, 900), ("dark", 1366, 900), ("light", 390, 844), ("dark", 390, 844)]
)
def test_axe_finds_no_violation_on_any_page(site, browser, scheme, width, height):
    errors: list[str] = []

    def new_page():
        ctx = browser.new_context(viewport={"width": width, "height": height}, locale="en-GB", color_scheme=scheme)
        pg = ctx.new_page()
        pg.on("pageerror", lambda e: errors.append(str(e)))
        return ctx, pg

    ctx, page = new_page()
    seeded = site["seeded"]
    pid = seeded.patient_ids[0]
    found: list[str] = []
    page.goto(site["base"] + "/#/login")
    found += scanned(page, "login", "#username")
    with LiveBoards(site["db"], seeded.device_ids):
        login(page, site["base"], "nurse")
        page.wait_for_selector(".tile")
        found += scanned(page, "overview")
        for where, hash_, ready in [
            ("patient", f"#/patients/{pid}?range=week", ("#speed-chart[data-ready='1']", "#daily-chart .main-svg")),
            ("patient, no data", f"#/patients/{site['empty']}", ()),
            ("alerts", "#/alerts", ("#alerts-table tbody tr[data-alert-id]",)),
            ("notifications", "#/webhooks", ()),
        ]:
            page.goto(f"{site['base']}/{hash_}")
            found += scanned(page, where, *ready)
        page.goto(f"{site['base']}/api/v1/patients/{pid}/report")
        found += scanned(page, "report", "body")
    ctx.close()
    ctx, page = new_page()
    login(page, site["base"], "relative")
    page.goto(f"{site['base']}/#/patients/{seeded.relative_patient_id}")
    found += scanned(page, "relative's patient", "#week-chart[data-ready='1']")
    ctx.close()
    ctx, page = new_page()
    login(page, site["base"], "admin")
    for where, hash_, ready in [
        ("devices", "#/admin/devices", "#devices-table"),
        ("users", "#/admin/users", "#users-table"),
    ]:
        page.goto(f"{site['base']}/{hash_}")
        found += scanned(page, where, ready)
    ctx.close()
    assert not found, "\n".join(found)
    assert not errors, f"JavaScript errors: {errors}"
