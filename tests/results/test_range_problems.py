"""A range the results routes cannot serve is a 422 in plain words naming the field, with the times in the
patient's time zone (the dashboard's custom range is typed in it): no "range longer than 31 days, 0:00:00"."""

from __future__ import annotations

from sqlalchemy import update

from carewatch.patients.models import Patient
from tests.support.api import assert_problem

V = "/api/v1"


def berlin(db, patient_id: int) -> None:
    with db.write() as s:
        s.execute(update(Patient).where(Patient.id == patient_id).values(timezone="Europe/Berlin"))


def test_a_range_too_long_says_how_long_and_the_limit_in_words(client, world, db):
    berlin(db, world["p1"])
    params = {"start": "2026-01-01T00:00:00Z", "end": "2026-02-15T12:00:00Z", "resolution_s": 300}
    body = assert_problem(
        client.get(f"{V}/patients/{world['p1']}/speed", headers=world["h"]["nurse"], params=params), 422
    )
    assert body["errors"] == [
        {
            "loc": ["end"],
            "msg": "The range from 01 Jan 2026 01:00 Europe/Berlin to 15 Feb 2026 13:00 Europe/Berlin is 45 days "
            "12 hours long; at most 31 days can be shown at once: choose a shorter range.",
        }
    ]
    assert body["detail"].endswith(body["errors"][0]["msg"]) and "0:00:00" not in body["detail"]
    # a finer resolution allows a day, and says why
    fine = {"start": "2026-01-01T00:00:00Z", "end": "2026-01-03T00:00:00Z", "resolution_s": 10}
    msg = assert_problem(client.get(f"{V}/patients/{world['p1']}/speed", headers=world["h"]["nurse"], params=fine), 422)
    assert "is 2 days long; at most 1 day can be shown at once at a resolution under a minute" in msg["detail"]


def test_an_inverted_range_asks_for_an_end_after_the_start(client, world, db):
    berlin(db, world["p1"])
    params = {"start": "2026-01-02T08:00:00Z", "end": "2026-01-02T06:30:00Z"}
    for route in ("speed", "bouts", "events"):
        body = assert_problem(
            client.get(f"{V}/patients/{world['p1']}/{route}", headers=world["h"]["nurse"], params=params), 422
        )
        assert body["errors"][0]["loc"] == ["end"]
        assert body["errors"][0]["msg"] == (
            "The start (02 Jan 2026 09:00 Europe/Berlin) must be before the end (02 Jan 2026 07:30 Europe/Berlin): "
            "choose an end after the start."
        )


def test_daily_days_out_of_order_or_too_far_apart(client, world):
    url = f"{V}/patients/{world['p1']}/daily"
    body = assert_problem(
        client.get(url, headers=world["h"]["rel1"], params={"from": "2026-03-02", "to": "2026-03-01"}), 422
    )
    assert body["errors"] == [
        {"loc": ["to"], "msg": "The first day (02 Mar 2026) must not be after the last (01 Mar 2026)."}
    ]
    body = assert_problem(
        client.get(url, headers=world["h"]["rel1"], params={"from": "2024-01-01", "to": "2026-03-01"}), 422
    )
    assert "is 790 days apart; at most 400 days can be asked at once" in body["detail"]
