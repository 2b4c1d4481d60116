"""The clinical report: its figures from the seeded week, who may open it, and the PDF Chromium prints of it."""

from __future__ import annotations

import re
import shutil
from datetime import timedelta
from zoneinfo import ZoneInfo

import numpy as np
import pytest
from sqlalchemy import select

from carewatch.alerts import service as alerts_service
from carewatch.alerts.models import Alert
from carewatch.patients.models import Patient
from carewatch.reports import router as reports_router
from carewatch.reports import service
from carewatch.windows.models import Bout
from tests.support import factories
from tests.support.api import assert_problem
from tests.support.fixtures import FakeClock

V = "/api/v1"


def _days(world):
    last = world["end"].astimezone(ZoneInfo("Europe/Berlin")).date()  # the seed's patients live in Berlin
    return last - timedelta(days=1), last


def test_report_figures_are_those_of_the_stored_bouts_and_days(client, world, db):
    first, last = _days(world)
    fall = factories.alert(db, world["p1"], start_at=world["end"] - timedelta(hours=2))
    with db.write() as s:
        alerts_service.acknowledge(s, alert_id=fall, actor="nurse", note=None)
    r = client.get(
        f"{V}/patients/{world['p1']}/report", headers=world["h"]["nurse"], params={"from": first, "to": last}
    )
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    page = r.text
    assert "Patient 01" in page and "Gait speed by day" in page and "possible fall" in page
    with db.session() as s:
        bouts = list(s.scalars(select(Bout).where(Bout.patient_id == world["p1"])))
        long_enough = [b for b in bouts if (b.end_at - b.start_at).total_seconds() >= service.MIN_BOUT_S]
        patient = s.get(Patient, world["p1"])
        report = service.clinical_report(
            s, patient=patient, first_day=first, last_day=last, staff=True, now=world["end"]
        )
    assert sum(d.gait.bouts for d in report.days) == len(long_enough)  # every bout of the seed is in these days
    assert sum(d.gait.shorter for d in report.days) == len(bouts) - len(long_enough)
    assert report.period_gait.bouts == len(long_enough)
    busiest = max(report.days, key=lambda d: d.gait.bouts)
    assert busiest.gait.speed and f"{busiest.gait.speed.median_mps:.2f}" in page
    assert report.period_gait.speed and 0.4 <= report.period_gait.speed.median_mps <= 1.2  # the seed: 0.4-1.1 m/s
    assert f"from {len(long_enough)} walking bouts of 10 s or longer" in page
    assert np.isclose(sum(d.observed_h for d in report.days), report.observed_h, atol=0.1)
    assert report.falls == 1 and report.alerts[0].acknowledged_after_min is not None
    assert re.search(r"<td>\d+ min</td>", page)  # how long the fall waited for a nurse


def test_staff_and_the_patients_relatives_open_it_no_one_else(client, world):
    h = world["h"]
    assert client.get(f"{V}/patients/{world['p1']}/report", headers=h["rel1"]).status_code == 200
    assert_problem(client.get(f"{V}/patients/{world['p2']}/report", headers=h["rel1"]), 404)
    assert_problem(client.get(f"{V}/patients/{world['p1']}/report"), 401)
    body = assert_problem(
        client.get(
            f"{V}/patients/{world['p1']}/report", headers=h["nurse"], params={"from": "2026-03-10", "to": "2026-01-01"}
        ),
        422,
    )
    assert "from" in body["detail"]
    assert_problem(client.get(f"{V}/patients/{world['p1']}/report", headers=h["nurse"], params={"format": "doc"}), 422)


def test_an_empty_period_says_so(client, world):
    r = client.get(
        f"{V}/patients/{world['p1']}/report",
        headers=world["h"]["nurse"],
        params={"from": "2025-01-01", "to": "2025-01-07"},
    )
    assert r.status_code == 200
    assert "No day with enough walking for a figure" in r.text and "No alerts in this period." in r.text
    assert "not given: 0 walking bouts" in r.text and "no board was worn in this period" in r.text


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_pdf_is_chromiums_print_of_the_page_on_a4(client, world):
    first, last = world["end"].date() - timedelta(days=27), world["end"].date()
    r = client.get(
        f"{V}/patients/{world['p1']}/report",
        headers=world["h"]["nurse"],
        params={"from": first, "to": last, "format": "pdf"},
    )
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf", r.text[:300]
    assert r.content.startswith(b"%PDF-") and "attachment" in r.headers["content-disposition"]
    pages = len(re.findall(rb"/Type\s*/Page[^s]", r.content))
    sizes = re.findall(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", r.content)
    assert 2 <= pages <= 6, pages  # a summary, a chart and 28 days of rows
    assert sizes and all(abs(float(w) - 595) < 2 and abs(float(h) - 842) < 2 for w, h in sizes)  # A4 in points


def test_the_digest_tells_a_relative_the_day_in_plain_words(client, world, db, monkeypatch):
    p1 = world["p1"]
    now = world["end"]
    if now.astimezone(ZoneInfo("Europe/Berlin")).hour == 0:  # just after midnight "today" has no window yet
        now -= timedelta(hours=1)
    monkeypatch.setattr(reports_router, "utcnow", FakeClock(now))
    fall = factories.alert(db, p1, start_at=now - timedelta(minutes=20))
    with db.write() as s:
        alert = s.get(Alert, fall)
        alert.created_at = now - timedelta(minutes=19)
        alerts_service.acknowledge(s, alert_id=fall, actor="nurse", note=None)
        alert.acknowledged_at = alert.created_at + timedelta(minutes=3)
    body = client.get(f"{V}/patients/{p1}/digest", headers=world["h"]["rel1"]).json()
    assert len(body["week"]) == 7 and body["week"][-1]["active_min"] > 0
    today = body["sentences"][0]
    assert today.startswith("Today Patient has been on the move for ") and "minute" in today
    assert body["sentences"][-1] == "1 alert today."
    assert body["alerts"] == [
        {"headline": body["alerts"][0]["headline"], "what_was_done": "A nurse took it on 3 minutes later."}
    ]
    assert "possible fall at" in body["alerts"][0]["headline"]
    assert_problem(client.get(f"{V}/patients/{world['p2']}/digest", headers=world["h"]["rel1"]), 404)
    empty = factories.patient(db, "Cora Quiet")
    body = client.get(f"{V}/patients/{empty}/digest", headers=world["h"]["nurse"]).json()
    first, night, last = body["sentences"]
    assert (first, last) == ("Nothing has been recorded for Cora today yet.", "No alerts today.")
    assert night in ("No data for last night (22:00–06:00).", "No data for tonight yet (since 22:00).")
    assert body["night"]["coverage"] == "none" and body["night"]["up_min"] is None
