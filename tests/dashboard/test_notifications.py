"""The Notifications page (#/webhooks) in a real browser (Debian's chromium through Playwright).

A small seeded site (three patients, users of each role, the relative linked to one patient) and one
real uvicorn for the module.  A relative adds an e-mail and an ntfy channel through the form (the
credentials never reach the page again), pauses, resumes, tests and deletes; an admin's subscription
made for the relative shows in the relative's list; a nurse reads without actions; at 390 px nothing is
wider than the screen.  Every step waits for its condition, never for a time.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from carewatch.bench.dashboard_site import PASSWORD, Server, migrated_sqlite, seed
from tests.support.browser import CHROMIUM, login, shot

pytestmark = pytest.mark.slow
playwright = pytest.importorskip("playwright.sync_api")

SMTP_PASSWORD = "pa55-Wt7q-mailsecret"
NTFY_TOKEN = "tk_z9y8x7w6v5u4secret"

if not Path(CHROMIUM).exists():
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("notifications")
    url = migrated_sqlite(tmp)
    seeded = seed(url, n_patients=3, week_patients=0, day_hours=2)
    server = Server(tmp, url)
    yield {"base": server.base, "seeded": seeded}
    server.stop()


def _page(browser, width=1280, height=900):
    context = browser.new_context(viewport={"width": width, "height": height})
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("console", lambda m: errors.append(m.text) if "Content Security Policy" in m.text else None)
    return context, pg, errors


@pytest.fixture
def page(browser):
    context, pg, errors = _page(browser)
    yield pg
    context.close()
    assert not errors, f"JavaScript errors: {errors}"


def _api(base: str, username: str) -> httpx.Client:
    c = httpx.Client(base_url=base + "/api/v1", timeout=20)
    r = c.post("/auth/login", json={"username": username, "password": PASSWORD})
    r.raise_for_status()
    c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return c


def _open(page, base: str) -> None:
    page.goto(f"{base}/#/webhooks")
    page.wait_for_selector("main[data-ready='1'] h1:has-text('Notifications')")


def _cards(page):
    return page.locator("#webhook-list [data-subscription-id]")


def test_relative_adds_email_and_ntfy_then_pauses_tests_and_deletes(site, page):
    base = site["base"]
    login(page, base, "relative")
    assert page.locator("#nav a:has-text('Notifications')").count() == 1
    _open(page, base)
    before = _cards(page).count()

    # a wrong Apprise URL: the API's problem names the field, shown beside it
    page.click("text=Add a subscription")
    page.select_option("dialog select[name='channel_type']", "apprise")
    page.fill("dialog input[name='url']", "nosuchservice://whatever")
    page.click("dialog button[type='submit']")
    page.wait_for_selector("dialog .field-error[data-field='url']")
    page.click("dialog button:has-text('Cancel')")
    page.wait_for_selector("dialog", state="detached")

    # e-mail: address and an SMTP account become the mailto URL
    page.click("text=Add a subscription")
    page.wait_for_selector("dialog input[name='to']")
    page.fill("dialog input[name='to']", "daughter@example.org")
    page.fill("dialog input[name='smtp_host']", "127.0.0.1")
    page.fill("dialog input[name='smtp_port']", "2525")
    page.fill("dialog input[name='smtp_user']", "carewatch")
    page.fill("dialog input[name='smtp_password']", SMTP_PASSWORD)
    page.uncheck("dialog input[name='smtp_tls']")
    assert page.locator("dialog input[name='follow_ups']:checked").count() == 4  # all on by default
    page.check("dialog input[name='kinds'][value='fall']")
    page.check("dialog input[name='quiet']")
    page.click("dialog button[type='submit']")
    page.wait_for_selector("dialog", state="detached")
    email = page.locator("#webhook-list .notif-card", has_text="E-mail")
    email.first.wait_for()
    text = email.first.inner_text()
    assert "mailto://" in text and "E-mail to daughter@example.org" in text and "Falls" in text and "22:00" in text

    # ntfy: topic, server and token become the ntfy URL
    page.click("text=Add a subscription")
    page.select_option("dialog select[name='channel_type']", "ntfy")
    page.fill("dialog input[name='topic']", "bert-alerts")
    page.fill("dialog input[name='ntfy_server']", "http://127.0.0.1:9")
    page.fill("dialog input[name='ntfy_token']", NTFY_TOKEN)
    page.uncheck("dialog input[name='follow_ups'][value='withdrawn']")
    page.click("dialog button[type='submit']")
    page.wait_for_selector("dialog", state="detached")
    ntfy = page.locator("#webhook-list .notif-card", has_text="ntfy push")
    ntfy.first.wait_for()
    assert "bert-alerts" in ntfy.first.inner_text() and "withdrawn" not in ntfy.first.inner_text()
    assert _cards(page).count() == before + 2
    html = page.content()
    assert SMTP_PASSWORD not in html and NTFY_TOKEN not in html  # stored encrypted, shown redacted

    # pause and resume
    ntfy.first.locator("button:has-text('Pause')").click()
    page.wait_for_selector("#webhook-list .notif-card:has-text('ntfy push') .notif-status:text-is('paused')")
    page.locator("#webhook-list .notif-card", has_text="ntfy push").first.locator("button:has-text('Resume')").click()
    page.wait_for_selector("#webhook-list .notif-card:has-text('ntfy push') .notif-status:text-is('active')")

    # a test message: a delivery appears on the card
    email.first.locator("button:has-text('Send test')").click()
    page.wait_for_selector(".toast:has-text('Test message queued')")
    page.wait_for_selector("#webhook-list .notif-card:has-text('E-mail') .notif-last:has-text('webhook.test')")
    shot(page, "notifications-relative")

    # delete (after confirming)
    page.once("dialog", lambda d: d.accept())
    page.locator("#webhook-list .notif-card", has_text="ntfy push").first.locator("button:has-text('Delete')").click()
    playwright.expect(_cards(page)).to_have_count(before + 1, timeout=15000)
    assert page.locator("#webhook-list .notif-card", has_text="ntfy push").count() == 0
    assert SMTP_PASSWORD not in page.content()


def test_admin_subscribes_the_relative_who_then_sees_it(site, page, browser):
    base, seeded = site["base"], site["seeded"]
    pid = seeded.relative_patient_id
    login(page, base, "admin")
    _open(page, base)
    page.select_option("#notif-filter", str(pid))
    page.wait_for_selector("main[data-ready='1'] #notif-filter")
    page.click("text=Add a subscription")
    page.select_option("dialog select[name='patient_id']", str(pid))
    page.wait_for_selector("dialog select[name='for_user_id'] option:has-text('Rita Relative')", state="attached")
    page.select_option("dialog select[name='for_user_id']", label="Rita Relative (daughter)")
    page.select_option("dialog select[name='channel_type']", "telegram")
    page.fill("dialog input[name='bot_token']", "123456:ABCdefSecretBotToken")
    page.fill("dialog input[name='chat_id']", "424242")
    page.fill("dialog input[name='description']", "Set up by the care home")
    with page.expect_response(
        lambda r: r.url.endswith(f"/patients/{pid}/webhooks") and r.request.method == "POST"
    ) as resp:
        page.click("dialog button[type='submit']")
    made = resp.value.json()
    page.wait_for_selector(f"#webhook-list [data-subscription-id='{made['id']}']")
    assert "Rita Relative" in page.locator(f"[data-subscription-id='{made['id']}']").inner_text()

    context, rel, errors = _page(browser)
    try:
        login(rel, base, "relative")
        _open(rel, base)
        card = rel.locator(f"#webhook-list [data-subscription-id='{made['id']}']")
        card.wait_for()
        assert "Set up by the care home" in card.inner_text()
        assert card.locator("button:has-text('Send test')").count() == 1
        assert "ABCdefSecretBotToken" not in rel.content()
    finally:
        context.close()
    assert not errors, errors


def test_nurse_reads_without_actions(site, page):
    base, seeded = site["base"], site["seeded"]
    c = _api(base, "admin")
    try:
        (rita,) = c.get(f"/patients/{seeded.relative_patient_id}/relatives").json()
        r = c.post(
            f"/patients/{seeded.relative_patient_id}/webhooks",
            json={"url": "ntfy://127.0.0.1:9/nurse-view", "for_user_id": rita["user_id"]},
        )
        assert r.status_code == 201, r.text
    finally:
        c.close()
    login(page, base, "nurse")
    _open(page, base)
    _cards(page).first.wait_for()
    assert page.locator("main button:has-text('Add a subscription')").count() == 0
    assert page.locator("#webhook-list button").count() == 0
    card = page.locator("#webhook-list .notif-card", has_text="nurse-view")
    assert card.count() == 1
    assert "Owner\nRita Relative" in card.inner_text()  # by name, not "user #3"


def test_narrow_screen_has_no_sideways_scroll(site, browser):
    c = _api(site["base"], "relative")  # a subscription of its own: the test may run first or alone
    try:
        r = c.post(
            f"/patients/{site['seeded'].relative_patient_id}/webhooks",
            json={"url": "ntfy://127.0.0.1:9/a-rather-long-topic-name-on-a-narrow-screen"},
        )
        assert r.status_code == 201, r.text
    finally:
        c.close()
    context, pg, errors = _page(browser, 390, 844)
    try:
        login(pg, site["base"], "relative")
        _open(pg, site["base"])
        _cards(pg).first.wait_for()
        wide = "() => [...document.querySelectorAll('main *, dialog *')].filter(e => e.getClientRects().length && e.getBoundingClientRect().right > innerWidth + 1).map(e => e.tagName + '.' + e.className)"
        assert pg.evaluate("document.documentElement.scrollWidth") <= 390
        assert pg.evaluate(wide) == []
        shot(pg, "notifications-390")
        pg.click("text=Add a subscription")
        pg.wait_for_selector("dialog input[name='to']")
        assert pg.evaluate(wide) == []
        assert pg.evaluate("document.documentElement.scrollWidth") <= 390
    finally:
        context.close()
    assert not errors, errors
