"""The admin forms and the login form in real Chromium (issue 23 items 4, 7, 8 and 10).

A board of the paper's pair registers with its sensors 0.1 m apart; a form that
the browser or the server refuses stays open with what was typed and says beside
each field what to change, in words; a patient's name cannot be blank and the
time zone is picked from the IANA list; a throttled login says its real wait.
Each test has its own SQLite file and an in-process uvicorn; the login
throttle's clock is the fake ``login_clock`` and the page's is Playwright's.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from sqlalchemy import select

from carewatch.accounts.models import User
from carewatch.devices.models import Device
from carewatch.patients.models import Patient
from tests.support.api import PASSWORD, make_user
from tests.support.browser import CHROMIUM, axe_violations, login, shot

pytestmark = pytest.mark.slow
playwright = pytest.importorskip("playwright.sync_api")
from playwright.sync_api import expect  # noqa: E402

if not Path(CHROMIUM).exists():
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)

expect.set_options(timeout=15000)


@pytest.fixture
def database_url(sqlite_template, tmp_path):
    """SQLite only: what is tested is the browser's side (the API's is tested on both databases)."""
    path = tmp_path / "carewatch.sqlite"
    shutil.copyfile(sqlite_template, path)
    return f"sqlite:///{path}"


@pytest.fixture
def admin_page(browser, live_server, db):
    make_user(db, "admin", "admin")
    context = browser.new_context(viewport={"width": 1366, "height": 768}, locale="en-GB")
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    login(page, live_server.url, "admin")
    yield page
    context.close()
    assert not errors, f"JavaScript errors: {errors}"


def rows(db, model):
    with db.session() as s:
        return list(s.scalars(select(model).order_by(model.id)))


def open_devices(page, base: str) -> None:
    page.goto(f"{base}/#/admin/devices")
    page.wait_for_selector("main h1:has-text('Devices and patients')")
    page.wait_for_selector("main .toolbar button:has-text('Register a board')")


def problem_of(page, field: str):
    return page.locator(f"dialog .form-row[data-field='{field}'] .field-problem")


def test_a_pair_registers_with_its_sensors_a_tenth_of_a_metre_apart(admin_page, live_server, db):
    page = admin_page
    open_devices(page, live_server.url)
    page.click("text=Register a board")
    dialog = page.locator("dialog[open]")
    dialog.locator("input[name='serial_number']").fill("CW-PAIR-1")
    dialog.locator("input[name='radio_id']").fill("4711")
    dialog.locator("select[name='kind']").select_option("pair")
    separation = dialog.locator("input[name='separation_m']")
    expect(separation).to_be_visible()
    assert (separation.get_attribute("min"), separation.get_attribute("max")) == ("0.01", "1")
    separation.fill("0.005")
    assert separation.evaluate("e => e.validity.rangeUnderflow")  # the browser knows the API's minimum
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "separation_m")).to_have_text("The sensor separation must be 0.01 or more.")
    expect(separation).to_have_attribute("aria-invalid", "true")
    assert dialog.locator("input[name='serial_number']").input_value() == "CW-PAIR-1"  # what was typed stays
    separation.fill("0.1")
    assert separation.evaluate("e => e.validity.valid"), "the browser refuses 0.1 m (a step of 1?)"
    page.click("dialog button[type='submit']")
    expect(page.locator("dialog[open]")).to_have_count(0)
    expect(page.locator("#devices-table")).to_contain_text("10 cm apart")
    [board] = rows(db, Device)
    assert (board.serial_number, board.radio_id, board.kind, board.separation_m) == ("CW-PAIR-1", 4711, "pair", 0.1)
    # a board of one accelerometer or the IMU board has no separation to give
    page.click("text=Register a board")
    expect(page.locator("dialog[open] input[name='separation_m']")).to_be_hidden()


def test_a_refused_board_keeps_what_was_typed_and_says_what_to_change(admin_page, live_server, db):
    page = admin_page
    open_devices(page, live_server.url)
    page.click("text=Register a board")
    dialog = page.locator("dialog[open]")
    dialog.locator("input[name='serial_number']").fill("   ")
    dialog.locator("input[name='radio_id']").fill("-1")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "serial_number")).to_have_text("Enter the serial number printed on the board.")
    expect(problem_of(page, "radio_id")).to_have_text("Radio ID must be 0 or more.")
    expect(dialog.locator("input[name='serial_number']")).to_be_focused()
    shot(page, "admin-board-form-problems", full_page=False)
    # the server's refusals too: beside the field (too long), or above the buttons (taken), never in a toast
    dialog.locator("input[name='serial_number']").fill("X" * 65)
    expect(problem_of(page, "serial_number")).to_be_hidden()  # corrected: the mark goes
    dialog.locator("input[name='radio_id']").fill("7")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "serial_number")).to_have_text("The serial number can be at most 64 characters long.")
    expect(problem_of(page, "radio_id")).to_be_hidden()
    dialog.locator("input[name='serial_number']").fill("CW-7")
    page.click("dialog button[type='submit']")
    expect(page.locator("dialog[open]")).to_have_count(0)
    page.click("text=Register a board")
    dialog = page.locator("dialog[open]")
    dialog.locator("input[name='serial_number']").fill("CW-8")
    dialog.locator("input[name='radio_id']").fill("7")
    page.click("dialog button[type='submit']")
    expect(dialog.locator(".form-problem")).to_have_text("Radio ID 7 is taken by board CW-7.")
    assert dialog.locator("input[name='serial_number']").input_value() == "CW-8"
    expect(page.locator("#toasts .toast-error")).to_have_count(0)
    assert [d.serial_number for d in rows(db, Device)] == ["CW-7"]


def test_a_patient_needs_a_name_and_a_time_zone_from_the_list(admin_page, live_server, db):
    page = admin_page
    open_devices(page, live_server.url)
    page.click("text=Add a patient")
    dialog = page.locator("dialog[open]")
    zone = dialog.locator("input[name='timezone']")
    options = page.locator(f"datalist#{zone.get_attribute('list')} option")
    assert options.count() > 300  # the IANA zones, searchable as one types
    assert "Europe/Berlin" in options.evaluate_all("os => os.map(o => o.value)")
    dialog.locator("input[name='display_name']").fill("   ")
    dialog.locator("input[name='room']").fill("7")
    zone.fill("Mars/Base")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "display_name")).to_have_text("Enter the patient's name.")
    expect(problem_of(page, "timezone")).to_have_text("Choose a time zone from the list (type a city, e.g. Berlin).")
    assert axe_violations(page) == []  # labels, descriptions and contrast of the marked form
    zone.fill("Berl")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "timezone")).to_contain_text("did you mean Europe/Berlin?")
    shot(page, "admin-patient-form-problems", full_page=False)
    assert rows(db, Patient) == []
    dialog.locator("input[name='display_name']").fill("  Ada Lovelace ")
    zone.fill("berlin")  # a city names its zone
    page.click("dialog button[type='submit']")
    expect(page.locator("dialog[open]")).to_have_count(0)
    expect(page.locator("#patients-table")).to_contain_text("Europe/Berlin")
    [patient] = rows(db, Patient)
    assert (patient.display_name, patient.timezone) == ("Ada Lovelace", "Europe/Berlin")
    # editing cannot blank the name either, and keeps what was typed
    page.click("#patients-table button:has-text('Edit')")
    dialog = page.locator("dialog[open]")
    assert dialog.locator("input[name='timezone']").input_value() == "Europe/Berlin"
    dialog.locator("input[name='display_name']").fill("")
    dialog.locator("input[name='room']").fill("12")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "display_name")).to_have_text("Enter the patient's name.")
    assert dialog.locator("input[name='room']").input_value() == "12"
    dialog.locator("input[name='display_name']").fill("Ada King")
    page.click("dialog button[type='submit']")
    expect(page.locator("#patients-table")).to_contain_text("Ada King")
    assert rows(db, Patient)[0].display_name == "Ada King"


def test_a_refused_user_keeps_what_was_typed_with_the_reason_beside_the_field(admin_page, live_server, db):
    page = admin_page
    page.goto(f"{live_server.url}/#/admin/users")
    page.wait_for_selector("#users-table")
    page.click("text=Add a user")
    dialog = page.locator("dialog[open]")
    dialog.locator("input[name='username']").fill("night nurse")
    dialog.locator("input[name='display_name']").fill("Nina Night")
    dialog.locator("input[name='password']").fill("password")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "username")).to_contain_text("no spaces")
    dialog.locator("input[name='username']").fill("nina")
    page.click("dialog button[type='submit']")
    expect(problem_of(page, "password")).to_contain_text("12 characters")
    expect(problem_of(page, "username")).to_be_hidden()
    assert dialog.locator("input[name='display_name']").input_value() == "Nina Night"
    assert [u.username for u in rows(db, User)] == ["admin"]  # nothing stored
    dialog.locator("input[name='password']").fill("a long night shift passphrase")
    page.click("dialog button[type='submit']")
    expect(page.locator("dialog[open]")).to_have_count(0)
    expect(page.locator("#users-table")).to_contain_text("Nina Night")


@pytest.fixture
def throttle_after_one_failure(monkeypatch):
    """Before the server starts (it reads its settings once): 3 s after the first wrong password."""
    monkeypatch.setenv("CAREWATCH_AUTH_THROTTLE_FREE_FAILURES", "1")
    monkeypatch.setenv("CAREWATCH_AUTH_THROTTLE_BASE_DELAY_S", "3")


def test_a_throttled_login_says_the_real_wait_and_counts_it_down(
    browser, throttle_after_one_failure, live_server, db, login_clock
):
    make_user(db, "nurse", "nurse")
    context = browser.new_context(viewport={"width": 1366, "height": 768}, locale="en-GB")
    try:
        page = context.new_page()
        page.clock.install()
        page.goto(live_server.url + "/")
        page.fill("#username", "nurse")
        page.fill("#password", "not the password")
        page.click("form button[type=submit]")
        expect(page.locator("#login-error")).to_have_text("User name or password is wrong.")
        page.clock.pause_at(page.evaluate("Date.now()"))
        with page.expect_response("**/auth/login") as answer:
            page.fill("#password", "the right one, too early")
            page.click("form button[type=submit]")
        assert (answer.value.status, answer.value.headers["retry-after"]) == (429, "3")
        expect(page.locator("#login-error")).to_have_text("Too many attempts: try again in 3 seconds.")
        page.clock.run_for(1000)
        expect(page.locator("#login-error")).to_have_text("Too many attempts: try again in 2 seconds.")
        page.clock.run_for(1000)
        expect(page.locator("#login-error")).to_have_text("Too many attempts: try again in 1 second.")
        page.clock.run_for(1000)
        expect(page.locator("#login-error")).to_have_text("You can try again now.")
        login_clock.advance(3)  # the server's wait is over too
        page.clock.resume()
        page.click("form button[type=submit]")
        expect(page.locator("#login-error")).to_have_text("User name or password is wrong.")  # still throttles
        page.fill("#password", PASSWORD)
        login_clock.advance(10)
        page.click("form button[type=submit]")
        page.wait_for_selector("main[data-ready]", timeout=20000)
    finally:
        context.close()
