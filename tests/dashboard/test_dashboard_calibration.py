"""The six-position calibration wizard in Chromium against a live board behind the demo's lossy radio.

A :class:`posed_board.PosedBoard` writes radio frames in real time into a pty
with the demo's 2 % loss and 0.5 % corruption, a real ``carewatch gateway``
process reads them and stores what arrives in the SQLite database that a real
uvicorn (``carewatch.api``) serves — the path of ``carewatch demo``.  An
admin walks the whole wizard: every position's indicator turns still, every
capture is accepted, the fit is stored, and it matches the board's true
offsets and gains.  Before that: "No frames from the board" only while it
is off, and the reason when reception is too poor to judge.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts.service import hash_password
from carewatch.accounts.settings import AuthSettings
from carewatch.bench.dashboard_site import PASSWORD, Server, migrated_sqlite
from carewatch.devices import repository as devices_repo
from carewatch.devices.models import Device
from carewatch.signal.calibrate import ORIENTATIONS
from carewatch.store.db import Database
from tests.support.browser import ARGS, CHROMIUM, login, shot
from tests.support.posed_board import PosedBoard

pytestmark = pytest.mark.slow
playwright = pytest.importorskip("playwright.sync_api")
if not Path(CHROMIUM).exists():
    pytest.skip("Debian's chromium is not installed (.ci/run installs it)", allow_module_level=True)

REPO = Path(__file__).resolve().parents[2]
RADIO_ID = 0xCA11B


@pytest.fixture
def live_site(tmp_path):
    url = migrated_sqlite(tmp_path)
    db = Database(url)
    with db.write() as s:
        accounts_repo.create_user(s, "admin", hash_password(PASSWORD, AuthSettings()), "admin", "Admin")
        device_id = devices_repo.register_device(s, serial_number="CAL-LIVE-1", radio_id=RADIO_ID, separation_m=0.1).id
    server = Server(tmp_path, url)
    board = PosedBoard(tmp_path / "board", radio_id=RADIO_ID, seed=21)  # switched on by the test
    log = open(tmp_path / "gateway.log", "wb")
    gateway = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "carewatch",
            "gateway",
            "--serial",
            str(tmp_path / "board"),
            "--database",
            url,
            "--spool",
            str(tmp_path / "spool"),
        ],
        cwd=REPO,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "CAREWATCH_DATA_DIR": str(tmp_path)},
    )
    try:
        yield {"base": server.base, "db": db, "device_id": device_id, "board": board, "tmp": tmp_path}
    finally:
        gateway.terminate()
        try:
            gateway.wait(10)
        except subprocess.TimeoutExpired:
            gateway.kill()
        log.close()
        board.close()
        server.stop()
        db.dispose()


@pytest.fixture
def page():
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        yield pg
        browser.close()
    assert not errors, f"JavaScript errors: {errors}"


def _indicator(page, still: str, timeout_ms: float = 15000) -> str:
    """Wait until the live indicator says still ('1') or not ('0') from judged frames; its text."""
    page.wait_for_selector(f"#still-indicator[data-still='{still}'][data-refusal='']", timeout=timeout_ms)
    return page.inner_text("#still-indicator")


def test_six_position_wizard_on_a_lossy_live_board(live_site, page):
    t_start = time.perf_counter()
    base, board, device_id = live_site["base"], live_site["board"], live_site["device_id"]
    login(page, base, "admin")
    page.goto(f"{base}/#/admin/devices/{device_id}/calibration")
    page.click("#start-calibration")
    # the board is still off: the only time the page may say so
    page.wait_for_selector("#still-indicator[data-refusal='no_frames']", timeout=15000)
    assert "No frames from the board — switch it on" in page.inner_text("#still-indicator")
    assert page.is_disabled("#capture")
    # switched on, in poor reception: the page says why it cannot judge, and a capture is refused for that reason
    board.loss_rate = 0.6
    board.start()
    page.wait_for_selector("#still-indicator[data-refusal='low_coverage']", timeout=20000)
    text = page.inner_text("#still-indicator")
    assert "of the samples of the last 3 s arrived" in text and "No frames" not in text, text
    page.click("#capture")
    page.wait_for_selector(".toast:has-text('Capture refused: only')", timeout=10000)
    assert "+x not captured. Refused: only" in page.inner_text("#capture-refusal")  # stays until the next try
    shot(page, "calibration-poor-reception", full_page=False)
    # the demo's radio (2 % lost): the board is in the admin's hands, so it is "moving"
    board.loss_rate = 0.02
    assert "moving" in _indicator(page, "0", 20000)
    for orientation in ORIENTATIONS:
        assert orientation in page.inner_text("#instruction")
        if orientation == ORIENTATIONS[0]:
            # laid flat with z up, though the wizard asks for x up: refused, and the page says which way to turn it
            board.pose("+z")
            _indicator(page, "1")
            page.click("#capture")
            refusal = page.wait_for_selector("#capture-refusal:has-text('z up')", timeout=15000).inner_text()
            assert "this capture has z up, not +x: turn the board so that its x axis points up" in refusal, refusal
            assert page.locator(f"li.step.done[data-orientation='{orientation}']").count() == 0
            board.handle()
            _indicator(page, "0")
        board.pose(orientation)
        text = _indicator(page, "1")
        assert "still" in text and "No frames" not in text
        assert page.is_enabled("#capture")
        if orientation == ORIENTATIONS[0]:
            shot(page, "calibration-lossy-still", full_page=False)
        gravity = page.inner_text("#gravity")
        coverage = float(gravity.split(" % of the samples arrived")[0].split("·")[-1])
        assert 85 <= coverage < 100, gravity  # frames were lost, and that is fine
        page.click("#capture")
        page.wait_for_selector(f"li.step.done[data-orientation='{orientation}']", timeout=15000)
        board.handle()  # turning it over to the next position
        if orientation != ORIENTATIONS[-1]:
            assert "moving" in _indicator(page, "0")
    page.wait_for_selector("#fit-preview")
    assert float(page.inner_text("#max-residual").split()[0]) < 0.05
    shot(page, "calibration-lossy-fit")
    page.click("#accept")
    page.wait_for_selector("#accepted:has-text('Stored as version 1')")
    page.wait_for_selector("#history-table tr[data-version='1'] .badge:has-text('current')")

    with httpx.Client(base_url=base) as c:
        token = c.post("/api/v1/auth/token", json={"username": "admin", "password": PASSWORD}).json()["access_token"]
        h = {"Authorization": f"Bearer {token}"}
        history = c.get(f"/api/v1/devices/{device_id}/calibrations", headers=h).json()
        quality = history[-1]["quality"]
        session = c.get(f"/api/v1/devices/{device_id}/calibration-sessions/{quality['session_id']}", headers=h).json()
    assert [v["version"] for v in history] == [1] and quality["method"] == "six_position"
    doc = history[-1]["document"]
    assert doc["mount"] == "foot"  # a slipper board unless the admin says otherwise
    truth = board.errors
    np.testing.assert_allclose(doc["zero_counts"], truth.zero_counts, atol=0.5)
    np.testing.assert_allclose(doc["counts_per_mps2"], truth.counts_per_mps2, rtol=0.004)
    assert doc["misalignment_rad"] == pytest.approx(truth.misalignment_rad, abs=0.005)
    captures = session["captures"]
    assert all(captures[o]["still"] and 0.9 < captures[o]["coverage"] < 1.0 for o in ORIENTATIONS), captures
    with live_site["db"].session() as s:
        dev = s.get(Device, device_id)
        crc_errors, frames = dev.crc_errors, dev.frames_stored
    assert board.lost > 0 and crc_errors > 0 and frames < board.sent
    # Worn in clothing instead: a new version with the same fit and the body mount.
    page.click("text=Calibrate again")
    page.select_option("#mount", "body")
    page.click("#save-mount")
    page.wait_for_selector("#history-table tr[data-version='2'] td.worn:has-text('clothing')")
    assert "now worn in clothing" in page.inner_text("#history-table tr[data-version='2']")
    with httpx.Client(base_url=base) as c:
        latest = c.get(f"/api/v1/devices/{device_id}/calibrations", headers=h).json()[-1]
    assert latest["document"]["mount"] == "body" and latest["document"]["zero_counts"] == doc["zero_counts"]
    assert (
        latest["effective_from"] == history[-1]["effective_from"] and latest["quality"]["mount_changed_from"] == "foot"
    )
    print(
        f"\nsix-position wizard on a lossy live board: {time.perf_counter() - t_start:.1f} s; "
        f"{board.sent} frames sent, {board.lost} lost, {board.corrupted} corrupted ({crc_errors} CRC errors)"
    )
