"""The annunciator of the dashboard in a real browser (Debian's chromium through Playwright).

Every open alert a staff member can see is announced until someone
acknowledges it: the banner on every view, the count of criticals in the tab
title, the alarm sound (repeating for critical, once for a warning, muted on
request) and desktop notifications.  One seeded SQLite database and one real
uvicorn for the module; each test starts from a board without open alerts and
raises the ones it needs straight in the database, as the worker would.  The
page polls every 0.5 s (``carewatch.pollMs``) and tests wait for conditions or
for poll answers, never for wall-clock bounds.
"""

from __future__ import annotations

import os
from datetime import UTC, datetime, timedelta

import httpx
import pytest
from sqlalchemy import delete, update

from carewatch.alerts.models import Alert, AlertSnooze
from carewatch.bench.dashboard_site import PASSWORD, LiveBoards, Server, migrated_sqlite, open_alert, seed
from carewatch.devices.models import Device
from carewatch.store.db import Database
from tests.support.browser import CHROMIUM, doc_shot, login, shot

pytestmark = pytest.mark.slow
playwright = pytest.importorskip("playwright.sync_api")
from playwright.sync_api import expect  # noqa: E402

if not os.path.exists(CHROMIUM):
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)

expect.set_options(timeout=15000)
CRIT_RGB = "rgb(155, 28, 28)"  # --crit in app.css

# Before the page's scripts: poll fast; a test may add more settings (e.g. a short alarm repeat).
FAST_POLL = "localStorage.setItem('carewatch.pollMs', '500');"
# Records desktop notifications instead of showing them (permission granted).
FAKE_NOTIFICATIONS = """
window.__notifications = [];
window.Notification = class {
  static permission = "granted";
  static requestPermission() { return Promise.resolve("granted"); }
  constructor(title, options) { window.__notifications.push({ title, ...options }); }
  addEventListener() {}
  close() {}
};
"""
# Headless Playwright lets every page play sound; a desktop browser keeps a
# page's audio suspended until the user has clicked or typed in it.  This gives
# the page that rule: "suspended", and resume() waits, until a real click or key
# (not navigator.userActivation: Playwright's own evaluations count as gestures).
AUTOPLAY_BLOCKED = """
let gesture = false;
for (const type of ["pointerdown", "keydown"]) {
  window.addEventListener(type, ev => { if (ev.isTrusted) gesture = true; }, { capture: true });
}
const RealAudioContext = window.AudioContext;
window.AudioContext = class extends RealAudioContext {
  #allowed = false;
  get state() { return this.#allowed ? super.state : "suspended"; }
  resume() {
    if (!gesture) return new Promise(() => {});
    this.#allowed = true;
    return super.resume().then(() => this.dispatchEvent(new Event("statechange")));
  }
};
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("annunciation")
    url = migrated_sqlite(tmp)
    seeded = seed(url, n_patients=8, week_patients=0, day_hours=3)
    db = Database(url)
    server = Server(tmp, url)
    with httpx.Client(base_url=server.base) as c:
        token = c.post("/api/v1/auth/token", json={"username": "admin", "password": PASSWORD}).json()["access_token"]
    yield {"base": server.base, "seeded": seeded, "db": db, "token": token}
    server.stop()
    db.dispose()


@pytest.fixture
def context(browser):
    ctx = browser.new_context(viewport={"width": 1366, "height": 900}, locale="en-GB")
    ctx.add_init_script(FAST_POLL)
    yield ctx
    ctx.close()


@pytest.fixture
def page(context):
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    yield pg
    assert not errors, f"JavaScript errors: {errors}"


@pytest.fixture(autouse=True)
def quiet_board(site):
    """Each test starts with every alert resolved and nothing snoozed."""
    with site["db"].write_session() as s:
        s.execute(update(Alert).where(Alert.status != "resolved").values(status="resolved", resolved_by="test"))
        s.execute(delete(AlertSnooze))
        s.commit()


def raise_alert(site, patient: int, kind="fall", severity="critical", summary="Possible fall", minutes_ago=5.0) -> int:
    """An open alert for the seeded patient number ``patient``, written as the worker writes it."""
    start = datetime.now(UTC) - timedelta(minutes=minutes_ago)
    with site["db"].write_session() as s:
        alert = open_alert(
            s,
            patient_id=site["seeded"].patient_ids[patient],
            kind=kind,
            severity=severity,
            summary=summary,
            start_at=start,
            end_at=start,
            evidence={"peak_g": 3.1, "rule": "impact_then_lying"} if kind == "fall" else {},
        )
        s.commit()
        return alert.id


def api_post(site, path: str, body: dict) -> dict:
    r = httpx.post(site["base"] + "/api/v1" + path, json=body, headers={"Authorization": f"Bearer {site['token']}"})
    assert r.status_code in (200, 201), r.text
    return r.json()


def plays(page) -> int:
    return page.evaluate("window.__carewatchAlarm.plays")


def wait_for_plays(page, n: int) -> None:
    """Wait until the alarm has sounded n times in all (a function, not an expression: the CSP forbids eval)."""
    page.wait_for_function("n => window.__carewatchAlarm.plays >= n", arg=n)


def wait_for_polls(page, n: int) -> None:
    """Wait for n more answers to the page's alert poll; each answer re-decides title, banner and sound."""
    page.evaluate(
        """n => new Promise((resolve, reject) => {
          let seen = 0;
          const on = () => { if (++seen >= n) { window.removeEventListener('carewatch:alerts', on); resolve(); } };
          window.addEventListener('carewatch:alerts', on);
          setTimeout(() => reject(new Error('no poll answers')), 30000);
        })""",
        n,
    )


def banner_row(page, alert_id: int):
    return page.locator(f"#alert-banner li[data-alert-id='{alert_id}']")


def test_critical_open_before_login_is_annunciated_until_acknowledged(site, page):
    fall = raise_alert(site, 0, minutes_ago=12)
    raise_alert(site, 1, kind="night_activity", severity="warning", summary="Active at night: 18 min", minutes_ago=30)
    login(page, site["base"], "nurse")
    # at login, without any new alert: the banner lists it, most severe first, and the title counts it
    expect(banner_row(page, fall)).to_be_visible()
    expect(page).to_have_title("(1) CareWatch")
    rows = page.locator("#alert-banner li[data-alert-id]")
    expect(rows).to_have_count(2)
    assert rows.nth(0).get_attribute("data-alert-id") == str(fall)
    assert "critical" in rows.nth(0).inner_text() and "unacknowledged for" in rows.nth(0).inner_text()
    # it stays on every view until someone acknowledges it
    for hash_ in ("#/alerts", f"#/patients/{site['seeded'].patient_ids[3]}", "#/"):
        page.goto(site["base"] + "/" + hash_)
        page.wait_for_selector("main[data-ready], #alerts-table")
        expect(banner_row(page, fall)).to_be_visible()
        expect(page).to_have_title("(1) CareWatch")
    banner_row(page, fall).locator("button[data-action='acknowledge']").click()
    page.fill("dialog textarea[name='note']", "On my way")
    page.click("dialog button[type='submit']")
    expect(banner_row(page, fall)).to_have_count(0)
    expect(page).to_have_title("CareWatch")
    expect(page.locator("#alert-banner li[data-alert-id]")).to_have_count(1)  # the warning still waits


def test_critical_alarm_repeats_and_mute_silences_the_sound_only(site, context, page):
    context.add_init_script("localStorage.setItem('carewatch.alarm.repeatS', '1');")
    fall = raise_alert(site, 2)
    login(page, site["base"], "nurse")
    wait_for_plays(page, 1)
    first = plays(page)
    wait_for_plays(page, first + 2)  # it repeats
    assert page.evaluate("window.__carewatchAlarm.lastSeverity") == "critical"
    assert page.get_attribute("body", "data-alarm-plays") == str(plays(page))
    # mute for 5 minutes: the mute is shown as a state, the sound stops, banner and title stay
    page.focus("#alarm-control button[data-mute-minutes='5']")
    page.keyboard.press("Enter")
    expect(page.locator("#alarm-state")).to_contain_text("Sound muted until")
    assert page.evaluate("document.activeElement.dataset.muteMinutes") == "5"  # the redraw kept the keyboard's place
    muted_at = plays(page)
    wait_for_polls(page, 6)  # 6 decisions over ≥ 2.5 s, each would have sounded the 1 s repeat
    assert plays(page) == muted_at
    expect(banner_row(page, fall)).to_be_visible()
    expect(page).to_have_title("(1) CareWatch")
    # the mute survives a reload (it is per browser) and is undone with one key press
    page.reload()
    page.wait_for_selector("main[data-ready]")
    expect(page.locator("#alarm-state")).to_contain_text("Sound muted until")
    page.focus("#unmute")
    page.keyboard.press("Enter")
    expect(page.locator("#alarm-state")).to_have_text("Sound on")
    wait_for_plays(page, plays(page) + 1)
    shot(page, "annunciation-sounding", full_page=False)


def test_warning_sounds_once_and_info_not_at_all(site, context, page):
    context.add_init_script("localStorage.setItem('carewatch.alarm.repeatS', '1');")
    raise_alert(site, 1, kind="inactivity", severity="info", summary="No movement for 3 hours", minutes_ago=60)
    login(page, site["base"], "nurse")
    expect(page.locator("#banner-toggle")).to_contain_text("1 info alert unacknowledged")  # folded: no critical
    page.click("#banner-toggle")
    expect(page.locator("#alert-banner li[data-severity='info']")).to_be_visible()
    wait_for_polls(page, 4)
    assert plays(page) == 0  # info: banner, no sound
    raise_alert(site, 3, kind="wandering", severity="warning", summary="Wandering (pacing) for 25 min")
    wait_for_plays(page, 1)
    assert page.evaluate("window.__carewatchAlarm.lastSeverity") == "warning"
    wait_for_polls(page, 6)
    assert plays(page) == 1  # once
    expect(page).to_have_title("CareWatch")  # the title counts criticals only


def test_a_critical_tile_stays_critical_when_its_data_is_stale(site, page):
    seeded = site["seeded"]
    quiet = seeded.patient_ids[-1]  # its board went quiet three hours ago
    raise_alert(site, len(seeded.patient_ids) - 1)
    login(page, site["base"], "nurse")
    tile = page.locator(f".tile[data-patient-id='{quiet}']")
    expect(tile).to_have_attribute("data-tone", "critical")
    assert "no data since" in tile.inner_text() and "still" not in tile.inner_text()
    assert "is-alarming" in tile.get_attribute("class")
    assert tile.evaluate("el => getComputedStyle(el).borderLeftColor") == CRIT_RGB
    assert page.locator(".tile").first.get_attribute("data-patient-id") == str(quiet)  # most urgent first


def test_a_board_that_stopped_reads_no_signal_never_still(site, page):
    seeded = site["seeded"]
    stopped = seeded.device_ids[-2]
    with site["db"].write_session() as s:
        s.execute(
            update(Device).where(Device.id == stopped).values(last_frame_at=datetime.now(UTC) - timedelta(minutes=1))
        )
        s.commit()
    with LiveBoards(site["db"], seeded.device_ids[:-2]):
        login(page, site["base"], "nurse")
        tile = page.locator(f".tile[data-patient-id='{seeded.patient_ids[-2]}']")
        expect(tile).to_have_attribute("data-state", "nosignal")
        assert "no signal since" in tile.inner_text() and "still" not in tile.inner_text()
        live = page.locator(".tile[data-state='still'], .tile[data-state='walking']")
        expect(live).to_have_count(len(seeded.device_ids) - 2)  # by the overview's next refresh at the latest


def test_tile_counts_open_and_acknowledged_apart(site, page):
    pid = site["seeded"].patient_ids[4]
    first = raise_alert(site, 4, minutes_ago=20)
    raise_alert(site, 4, minutes_ago=3)
    api_post(site, f"/alerts/{first}/acknowledge", {"note": "seen"})
    login(page, site["base"], "nurse")
    row = page.locator(f".tile[data-patient-id='{pid}'] .alert-count[data-severity='critical']")
    expect(row).to_have_attribute("data-open", "1")
    expect(row).to_have_attribute("data-acknowledged", "1")
    text = row.inner_text()
    assert "2 critical" in text and "1 open" in text and "1 acknowledged" in text
    # the alerts list shows the acknowledged one differently from the open one
    page.goto(site["base"] + "/#/alerts?status=unresolved")
    acked = page.locator(f"tr[data-alert-id='{first}']")
    expect(acked).to_have_attribute("data-status", "acknowledged")
    assert "alert-acknowledged" in acked.get_attribute("class")
    assert page.locator("tr.alert-open-critical").count() == 1


def test_new_alert_notifies_the_desktop_once(site, context, page):
    context.add_init_script(FAKE_NOTIFICATIONS)
    raise_alert(
        site, 5, kind="wandering", severity="warning", summary="Pacing"
    )  # open at login: banner, no notification
    login(page, site["base"], "nurse")
    expect(page.locator("#alert-banner li[data-alert-id]")).to_have_count(1)
    fall = raise_alert(site, 6, summary="Possible fall just now", minutes_ago=0)
    page.wait_for_function("() => window.__notifications.length >= 1")
    note = page.evaluate("window.__notifications[0]")
    assert note["tag"] == f"carewatch-incident-{fall}" and note["requireInteraction"] is True  # one per incident
    assert note["title"].startswith("Critical alert")
    wait_for_polls(page, 4)
    assert page.evaluate("window.__notifications.length") == 1


def test_a_tab_not_clicked_yet_asks_for_one_click_to_enable_the_sound(site, context, page):
    context.add_init_script(AUTOPLAY_BLOCKED)
    raise_alert(site, 2)
    login(page, site["base"], "nurse")
    expect(page.locator("#alarm-state")).to_have_text("Sound on")  # the click on "Log in" lets the tab play sound
    # a second tab opened later in the shift: logged in, but nobody has clicked in it yet
    tab = context.new_page()
    tab.goto(site["base"] + "/")
    prompt = tab.locator("#alarm-prompt")
    expect(prompt.locator("#enable-sound")).to_be_visible()
    assert "only after a click" in prompt.inner_text()
    expect(tab.locator("#alarm-state")).to_contain_text("blocked")
    expect(tab.locator("#alert-banner li[data-severity='critical']")).to_be_visible()  # silent, but shown
    assert plays(tab) == 0
    tab.click("#enable-sound")
    wait_for_plays(tab, 1)
    expect(prompt.locator("#enable-sound")).to_have_count(0)
    tab.close()


def test_snooze_says_what_it_silences_and_shows_until_when_and_by_whom(site, page):
    fall = raise_alert(site, 2)
    login(page, site["base"], "nurse")
    expect(page).to_have_title("(1) CareWatch")
    page.goto(site["base"] + "/#/alerts")
    page.locator(f"tr[data-alert-id='{fall}'] button[data-action='snooze']").click()
    dialog = page.locator("dialog")
    assert "silences" in dialog.inner_text()
    assert dialog.locator("input[name='scope'][value='staff']").is_checked()  # staff alarms by default
    dialog.locator("input[name='scope'][value='both']").check()
    with page.expect_request(lambda r: r.url.endswith(f"/alerts/{fall}/snooze")) as req:
        dialog.locator("button[type='submit']").click()
    assert req.value.post_data_json["scope"] == "both"
    page.wait_for_selector(".toast:has-text('snoozed')")
    # still listed, but snoozed: no title count, and it says until when and by whom
    row = banner_row(page, fall)
    expect(row).to_have_class("banner-alert is-snoozed")
    expect(row).to_contain_text("by Nina Nurse")
    assert "snoozed until" in row.inner_text()
    expect(page).to_have_title("CareWatch")
    expect(page.locator(f"tr[data-alert-id='{fall}'] .status-snoozed")).to_be_visible()
    expect(page.locator(f"tr[data-alert-id='{fall}']")).to_contain_text("staff alarms and relatives' notifications")


def test_relatives_get_no_annunciation(site, page):
    raise_alert(site, 1, minutes_ago=2)  # the relative's patient
    login(page, site["base"], "relative")
    tile = page.locator(".tile")
    expect(tile).to_have_count(1)
    expect(tile.locator(".alert-count[data-severity='critical']")).to_be_visible()
    wait_for_polls(page, 4)
    assert page.is_hidden("#alert-banner")
    assert page.is_hidden("#alarm-control") and page.is_hidden("#alarm-prompt")
    assert page.title() == "CareWatch"
    assert plays(page) == 0


@pytest.mark.parametrize("width,height", [(1366, 900), (390, 844)])
def test_screenshots_of_the_annunciating_overview(site, browser, width, height):
    raise_alert(site, 0, summary="Possible fall (impact 3.1 g, impact_then_lying)", minutes_ago=4)
    raise_alert(site, 3, kind="wandering", severity="warning", summary="Wandering (pacing) for 25 min", minutes_ago=26)
    acked = raise_alert(
        site, 2, kind="night_activity", severity="warning", summary="Active at night: 18 min", minutes_ago=40
    )
    api_post(site, f"/alerts/{acked}/acknowledge", {"note": "Settled her back to bed"})
    raise_alert(
        site, 7, kind="sensor_offline", severity="warning", summary="Board sent nothing for 3 h", minutes_ago=180
    )
    ctx = browser.new_context(viewport={"width": width, "height": height}, locale="en-GB", timezone_id="Europe/Berlin")
    ctx.add_init_script(FAST_POLL)
    # every board sends but the last, which went quiet three hours ago
    with LiveBoards(site["db"], site["seeded"].device_ids[:-1]):
        try:
            page = ctx.new_page()
            login(page, site["base"], "nurse")
            # the critical in red, a row of its own; the two warnings folded into one line of counts
            expect(page.locator("#banner-critical li[data-alert-id]")).to_have_count(1)
            expect(page.locator("#banner-toggle")).to_contain_text("2 warnings unacknowledged")
            expect(page.locator("#banner-others-list")).to_be_hidden()
            page.wait_for_selector(".tile .sparkline")
            expect(page.locator(".tile[data-state='nosignal']")).to_have_count(0)
            not_now = page.locator("#alarm-prompt button:has-text('Not now')")
            if not_now.count():  # the notification question, when the browser has not answered it yet
                not_now.click()
            doc_shot(page, f"annunciation-{width}")
        finally:
            ctx.close()
