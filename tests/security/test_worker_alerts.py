"""What a relative gets of the alerts a real worker raises (issue 24, "alerts with the worker running").

A real uvicorn and a real ``carewatch worker`` process on the same database.  The relative's patient
wears two simulated boards: one records a fall (the worker raises ``fall`` and, the board being silent
since, ``no_signal_after_fall`` in the same incident), the other a still patient through a calibration it
no longer matches (``calibration_drift``, an admins' kind).  The relative subscribed two endpoints: a
real receiver, and one that answers 410 Gone, which the worker switches off (``webhook_disabled``, the
other admins' kind).  The staff, under login names found nowhere else, acknowledge and resolve with
notes, add a staff-only and a shared note, and snooze the kind.

The relative then reads the alerts, their trails, the patient's counts, the digest, the report (HTML)
and the messages their receiver got: the shared note is there, the staff's notes, the staff's logins,
the snooze and the admins' alerts are nowhere; the staff's answers have them (so each check can fail).
"""

from __future__ import annotations

from dataclasses import replace
from datetime import timedelta

import httpx
import pytest

from carewatch.alerts.enums import AlertKind
from carewatch.sim import simulate
from carewatch.store.models import utcnow
from carewatch.webhooks.listen import Receiver
from tests.support.api import make_user, session_for
from tests.support.worker import add_board, ingest_sim, start_worker, stop_process, wait_for

pytestmark = pytest.mark.slow

ADMIN_LOGIN, NURSE_LOGIN = "adm.w7rk", "nrs.w7rk"
STAFF_MARK = "STAFF-ONLY-9d4a"  # in every note the staff write for the staff
SHARED = "She is resting comfortably now."
ADMIN_KINDS = {AlertKind.CALIBRATION_DRIFT, AlertKind.WEBHOOK_DISABLED}
ADMIN_WORDS = ("Recalibrate", "the board needs calibrating", "switched off after failures", "calibration_drift")
LEAK_MARKS = (ADMIN_LOGIN, NURSE_LOGIN, STAFF_MARK, "webhook_disabled", *ADMIN_WORDS)


@pytest.fixture
def loopback_targets(monkeypatch):
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")  # before the server starts


def _ok(r: httpx.Response) -> dict:
    assert r.status_code in (200, 201), r.text
    return r.json()


def _leaks(text: str) -> list[str]:
    return [mark for mark in LEAK_MARKS if mark in text]


@pytest.fixture
def worked(loopback_targets, site, tmp_path):
    """The site after the worker raised the alerts and the staff dealt with them (the module's docstring)."""
    http, p1 = site.http, site.p1
    admin = session_for(site.db, make_user(site.db, ADMIN_LOGIN, "admin"))
    nurse = session_for(site.db, make_user(site.db, NURSE_LOGIN, "nurse"))
    rel = site.h["rel1"]
    start = utcnow() - timedelta(minutes=6)
    fall = simulate("fall", seed=1, duration_s=120)
    still = simulate("none", seed=2, duration_s=120)
    drifted = replace(still.calibration, counts_per_mps2=still.calibration.counts_per_mps2 * 1.06)  # reads 6 % low
    _, fall_board = add_board(site.db, fall, serial="WK-FALL", radio_id=0xC0F1, start_at=start, patient_id=p1)
    _, still_board = add_board(
        site.db,
        still,
        serial="WK-DRIFT",
        radio_id=0xC0F2,
        start_at=start,
        patient_id=p1,
        calibration=drifted,
        thresholds={"drift_min_still_s": 20.0},
    )
    receiver = Receiver(None).start()
    gone = Receiver(None, status=410).start()
    receiver.secret = _ok(http.post(f"/api/v1/patients/{p1}/webhooks", headers=rel, json={"url": receiver.url}))[
        "secret"
    ]
    _ok(http.post(f"/api/v1/patients/{p1}/webhooks", headers=rel, json={"url": gone.url}))
    quiet = {"kind": "no_signal_after_fall", "minutes": 60, "scope": "relatives", "note": f"{STAFF_MARK} family"}
    _ok(http.post(f"/api/v1/patients/{p1}/snoozes", headers=nurse, json=quiet))  # in force when it is raised
    worker = start_worker(site.db.url, tmp_path / "worker.log", "relative-view")

    def raised() -> dict[str, list[dict]] | None:
        found: dict[str, list[dict]] = {}
        for a in http.get("/api/v1/alerts", headers=nurse, params={"patient_id": p1}).json():
            found.setdefault(a["kind"], []).append(a)
        return found if {AlertKind.FALL, AlertKind.NO_SIGNAL_AFTER_FALL, *ADMIN_KINDS} <= set(found) else None

    def events() -> list[str]:
        return [m["payload"]["type"] for m in receiver.verified()]

    try:
        ingest_sim(site.db, fall_board, fall, start_at=start)
        ingest_sim(site.db, still_board, still, start_at=start)
        found = wait_for(raised, 180, 0.5)
        wait_for(lambda: "alert.created" in events(), 60, 0.2)
        # the fall the board's silence followed: acknowledging and resolving it takes the silence's alert along
        fall_id = found[AlertKind.NO_SIGNAL_AFTER_FALL][0]["incident_id"]
        drift_id = found[AlertKind.CALIBRATION_DRIFT][0]["id"]
        _ok(http.post(f"/api/v1/alerts/{fall_id}/acknowledge", headers=nurse, json={"note": f"{STAFF_MARK} ack"}))
        _ok(http.post(f"/api/v1/alerts/{fall_id}/notes", headers=nurse, json={"text": f"{STAFF_MARK} GP to call"}))
        shared = {"text": SHARED, "visibility": "relatives"}
        _ok(http.post(f"/api/v1/alerts/{fall_id}/notes", headers=nurse, json=shared))
        snooze = {"minutes": 30, "note": f"{STAFF_MARK} snooze", "scope": "staff"}
        _ok(http.post(f"/api/v1/alerts/{fall_id}/snooze", headers=nurse, json=snooze))
        _ok(http.post(f"/api/v1/alerts/{drift_id}/acknowledge", headers=admin, json={"note": f"{STAFF_MARK} drift"}))
        _ok(http.post(f"/api/v1/alerts/{fall_id}/resolve", headers=admin, json={"note": f"{STAFF_MARK} resolved"}))
        wait_for(lambda: {"alert.acknowledged", "alert.resolved"} <= set(events()), 60, 0.2)
    finally:
        stop_process(worker)
        receiver.stop()
        gone.stop()
    kinds = {kind: [a["id"] for a in alerts] for kind, alerts in found.items()}
    return {"nurse": nurse, "kinds": kinds, "fall": fall_id, "receiver": receiver}


def test_a_relative_reads_what_the_worker_raised_without_the_staffs_notes_or_the_admins_alerts(worked, site):
    http, p1, rel, nurse = site.http, site.p1, site.h["rel1"], worked["nurse"]
    fall_id, found = worked["fall"], worked["kinds"]
    admin_ids = [i for kind in ADMIN_KINDS for i in found[kind]]
    relatives_ids = sorted(i for kind, ids in found.items() if kind not in ADMIN_KINDS for i in ids)
    seen: list[str] = []

    def get(path: str, headers=rel, **params) -> httpx.Response:
        r = http.get(f"/api/v1{path}", headers=headers, params=params)
        if headers is rel:
            seen.append(f"{path} {r.text}")
        return r

    # the staff's answers carry all of it: each check below can fail
    staff_list = get("/alerts", nurse, patient_id=p1).json()
    assert {a["kind"] for a in staff_list} >= ADMIN_KINDS
    staff_trail = get(f"/alerts/{fall_id}/audit", nurse).text
    assert STAFF_MARK in staff_trail and NURSE_LOGIN in staff_trail and SHARED in staff_trail
    assert "the board needs calibrating" in get(f"/patients/{p1}/report", nurse, format="html").text
    staff_counts = get(f"/patients/{p1}", nurse).json()["status"]["open_alerts"]

    listed = get("/alerts", patient_id=p1).json()
    assert sorted(a["id"] for a in listed) == relatives_ids
    for alert in listed + [get(f"/alerts/{i}").json() for i in relatives_ids]:
        assert alert["acknowledge_note"] is None and alert["resolve_note"] is None, alert
        assert alert["acknowledged_by"] in (None, "care staff") and alert["resolved_by"] in (None, "care staff")
        assert alert["snoozed_until"] is None and alert["snoozed_by_name"] is None
    for admin_id in admin_ids:
        assert get(f"/alerts/{admin_id}").status_code == 404
        assert get(f"/alerts/{admin_id}/audit").status_code == 404

    trail = get(f"/alerts/{fall_id}/audit").json()
    assert [e["details"]["text"] for e in trail if e["action"] == "note"] == [SHARED]
    assert {e["actor"] for e in trail} <= {"care staff", "system"}
    assert {"created", "acknowledged", "resolved"} <= {e["action"] for e in trail}
    assert "snoozed" in {e["action"] for e in get(f"/alerts/{fall_id}/audit", nurse).json()}
    silence = found[AlertKind.NO_SIGNAL_AFTER_FALL][0]
    assert STAFF_MARK in get(f"/alerts/{silence}", nurse).json()["acknowledge_note"]
    assert get(f"/alerts/{silence}").json()["status"] == "resolved"
    staff_created = get(f"/alerts/{silence}/audit", nurse).json()[0]
    assert staff_created["action"] == "created" and staff_created["details"]["snoozed_until"]
    for alert_id in relatives_ids:  # the silence's alert too, acknowledged and resolved along with the fall
        entries = get(f"/alerts/{alert_id}/audit").json()
        assert all(e["action"] != "note" or e["details"]["visibility"] == "relatives" for e in entries)
        # snoozes are the staff's: not who, not until when, not whom they silence
        assert all(e["action"] != "snoozed" and "snoozed_until" not in e["details"] for e in entries), entries

    counts = get(f"/patients/{p1}").json()["status"]["open_alerts"]
    assert sum(counts.values()) < sum(staff_counts.values())  # the admins' open alerts are not counted
    open_relatives = [a for a in listed if a["status"] != "resolved"]
    assert sum(counts.values()) == len(open_relatives)

    digest = get(f"/patients/{p1}/digest").json()
    assert len(digest["alerts"]) == len(relatives_ids)
    assert f"{len(relatives_ids)} alert{'' if len(relatives_ids) == 1 else 's'} today." in digest["sentences"]

    report = get(f"/patients/{p1}/report", format="html").text
    assert "possible fall" in report

    # the endpoint the worker switched off: the relative reads why (the admins' alert about it stays theirs)
    (off,) = [sub for sub in get("/webhooks").json() if sub["disabled_at"]]
    assert off["disabled_reason"] == "endpoint answered 410 Gone"
    assert get(f"/webhooks/{off['id']}/deliveries").status_code == 200

    for message in worked["receiver"].verified():
        body = message["body"].decode()
        assert not _leaks(body), (message["payload"]["type"], _leaks(body))
    leaks = {entry.split(" ", 1)[0]: _leaks(entry) for entry in seen if _leaks(entry)}
    assert not leaks, leaks
