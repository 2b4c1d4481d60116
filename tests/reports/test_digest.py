"""The digest's sentence about a night covers that night: the current one or the last completed one, by the
patient's night hours in the patient's zone, and says when there is no data or only part of it."""

from __future__ import annotations

import time
from datetime import UTC, date, datetime, timedelta
from zoneinfo import ZoneInfo

import pytest

from carewatch.alerts import service as alerts_service
from carewatch.reports import router as reports_router
from tests.support import factories
from tests.support.api import make_user, session_for
from tests.support.fixtures import FakeClock

V = "/api/v1"
D = date(2026, 12, 23)  # a Wednesday in winter: Berlin is UTC+1, New York UTC-5
ZONES = ["Europe/Berlin", "America/New_York"]


@pytest.fixture(autouse=True)
def server_zone(monkeypatch):
    """The server runs in a zone of neither patient (Asia/Kolkata, UTC+05:30): a day or hour taken from the
    server's clock instead of the patient's would show."""
    monkeypatch.setenv("TZ", "Asia/Kolkata")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


def local(zone: str, day: date, hh: int, mm: int = 0) -> datetime:
    return datetime(day.year, day.month, day.day, hh, mm, tzinfo=ZoneInfo(zone))


def up(start: datetime, minutes: int):
    """Moving the whole of each minute for ``minutes`` minutes from ``start``."""
    return lambda t: 60.0 if start <= t < start + timedelta(minutes=minutes) else 0.0


class Ward:
    def __init__(self, client, db, monkeypatch, zone: str, name: str = "Ada Lovelace") -> None:
        self.client, self.db, self.monkeypatch, self.zone = client, db, monkeypatch, zone
        self.patient = factories.patient(db, name, timezone=zone)
        self.device = factories.board(db, worn_by=self.patient, since=local(zone, D - timedelta(days=3), 0))
        self.headers = session_for(db, make_user(db, "nurse", "nurse"))

    def data(self, start: datetime, end: datetime, moving=0.0) -> None:
        factories.analysed(
            self.db,
            self.patient,
            device_id=self.device,
            start_at=start,
            end_at=end,
            moving_s=moving,
            timezone=self.zone,
        )

    def digest(self, at: datetime) -> dict:
        self.monkeypatch.setattr(reports_router, "utcnow", FakeClock(at.astimezone(UTC)))
        r = self.client.get(f"{V}/patients/{self.patient}/digest", headers=self.headers)
        assert r.status_code == 200, r.text
        return r.json()

    def night(self, at: datetime) -> str:
        said = [s for s in self.digest(at)["sentences"] if "night" in s]
        assert len(said) == 1, said
        return said[0]


@pytest.mark.parametrize("zone", ZONES)
def test_a_fall_tonight_with_data_since_then_is_no_calm_last_night(client, db, monkeypatch, zone):
    # The Bert: at 23:25 there were data only since 23:05 (analysed up to 23:20), and the page said
    # "Last night was calm."
    ward = Ward(client, db, monkeypatch, zone, name="Bert Bloggs")
    ward.data(local(zone, D, 23, 5), local(zone, D, 23, 20))
    factories.alert(db, ward.patient, start_at=local(zone, D, 23, 6))
    body = ward.digest(local(zone, D, 23, 25))
    assert [s for s in body["sentences"] if "night" in s] == [
        "Tonight (since 22:00): partial data since 23:05; calm in that time."
    ]
    night = body["night"]
    assert night["so_far"] is True and night["coverage"] == "partial"
    assert datetime.fromisoformat(night["start_at"]) == local(zone, D, 22)
    assert datetime.fromisoformat(night["observed_from"]) == local(zone, D, 23, 5)
    assert night["observed_min"] == 15 and night["up_min"] == 0


@pytest.mark.parametrize("zone", ZONES)
def test_minutes_from_tonight_are_not_called_last_night(client, db, monkeypatch, zone):
    # The Ada: "up and about for 14 minutes last night" about minutes of tonight, with no data
    # for last night at all.
    ward = Ward(client, db, monkeypatch, zone)
    ward.data(local(zone, D, 22), local(zone, D, 23, 20), moving=up(local(zone, D, 22, 30), 14))
    assert ward.night(local(zone, D, 23, 25)) == "Ada has been up and about for 14 minutes tonight (since 22:00)."


@pytest.mark.parametrize("zone", ZONES)
def test_either_side_of_the_nights_start(client, db, monkeypatch, zone):
    ward = Ward(client, db, monkeypatch, zone)
    # Up from 23:00 to 23:14 of the evening before: the part of last night on the previous calendar day.
    ward.data(
        local(zone, D - timedelta(days=1), 21),
        local(zone, D, 21, 50),
        moving=up(local(zone, D - timedelta(days=1), 23), 14),
    )
    assert ward.night(local(zone, D, 21, 59)) == "Ada was up and about for 14 minutes last night (22:00–06:00)."
    assert ward.night(local(zone, D, 22, 1)) == "No data for tonight yet (since 22:00)."


@pytest.mark.parametrize("zone", ZONES)
def test_either_side_of_midnight_and_of_the_nights_end(client, db, monkeypatch, zone):
    ward = Ward(client, db, monkeypatch, zone)
    tomorrow = D + timedelta(days=1)
    ward.data(local(zone, D, 22), local(zone, tomorrow, 7), moving=up(local(zone, D, 23, 30), 14))
    ward.data(local(zone, tomorrow, 7), local(zone, tomorrow, 8), moving=up(local(zone, tomorrow, 7, 10), 10))
    tonight = "Ada has been up and about for 14 minutes tonight (since 22:00)."
    assert ward.night(local(zone, D, 23, 59)) == tonight
    assert ward.night(local(zone, tomorrow, 0, 1)) == tonight
    assert ward.night(local(zone, tomorrow, 5, 59)) == tonight
    last_night = "Ada was up and about for 14 minutes last night (22:00–06:00)."
    assert ward.night(local(zone, tomorrow, 6, 1)) == last_night
    assert ward.night(local(zone, tomorrow, 8, 30)) == last_night  # the 10 minutes up after 07:00 are the day's
    assert ward.digest(local(zone, tomorrow, 8, 30))["night"]["coverage"] == "full"


@pytest.mark.parametrize("zone", ZONES)
def test_no_data_and_data_for_part_of_last_night(client, db, monkeypatch, zone):
    ward = Ward(client, db, monkeypatch, zone)
    tomorrow = D + timedelta(days=1)
    ward.data(local(zone, D, 8), local(zone, D, 20))
    assert ward.night(local(zone, D, 20, 30)) == "No data for last night (22:00–06:00)."
    ward.data(local(zone, D, 22), local(zone, tomorrow, 1))  # the board stopped at 01:00
    assert (
        ward.night(local(zone, tomorrow, 10))
        == "Last night (22:00–06:00): partial data 22:00–01:00; calm in that time."
    )
    ward.data(local(zone, tomorrow, 4), local(zone, tomorrow, 6), moving=up(local(zone, tomorrow, 5), 20))
    assert ward.night(local(zone, tomorrow, 10)) == (
        "Last night (22:00–06:00): partial data, 5 h of the 8 h; up and about for 20 minutes in that time."
    )


@pytest.mark.parametrize("zone", ZONES)
def test_the_patients_own_night_hours(client, db, monkeypatch, zone):
    ward = Ward(client, db, monkeypatch, zone)
    with db.write() as s:
        alerts_service.set_thresholds(s, patient_id=ward.patient, overrides={"night_hours": [21, 7]})
    tomorrow = D + timedelta(days=1)
    ward.data(local(zone, D, 21), local(zone, tomorrow, 7), moving=up(local(zone, D, 21, 5), 12))
    assert ward.night(local(zone, D, 20, 59)) == "No data for last night (21:00–07:00)."
    assert ward.night(local(zone, D, 21, 40)) == "Ada has been up and about for 12 minutes tonight (since 21:00)."
    assert ward.night(local(zone, tomorrow, 7, 30)) == "Ada was up and about for 12 minutes last night (21:00–07:00)."
