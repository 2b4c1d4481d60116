"""``/site``: shift times and alarm timing for every dashboard, from the settings."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from carewatch.api.app import create_app
from carewatch.api.settings import ApiSettings
from tests.support.api import assert_problem


def test_every_signed_in_role_reads_the_sites_timing(client, world):
    for who in ("admin", "nurse", "rel1"):
        body = client.get("/api/v1/site", headers=world["h"][who]).json()
        assert body == {
            "shift_starts": ["07:00", "15:00", "23:00"],
            "alarm_repeat_s": 30.0,
            "escalate_critical_after_s": 300.0,
            "escalate_warning_after_s": 1800.0,
        }
    assert_problem(client.get("/api/v1/site"), 401)


def test_shift_times_come_from_the_setting(api_env, monkeypatch, world):
    monkeypatch.setenv("CAREWATCH_API_SHIFT_STARTS", "22:00, 6:00,14:00")
    monkeypatch.setenv("CAREWATCH_API_ALARM_REPEAT_S", "60")
    with TestClient(create_app()) as c:
        body = c.get("/api/v1/site", headers=world["h"]["nurse"]).json()
    assert body["shift_starts"] == ["06:00", "14:00", "22:00"] and body["alarm_repeat_s"] == 60.0


@pytest.mark.parametrize("value", ["7", "25:00", "07:60", "07:00,07:00", "", "seven"])
def test_a_shift_time_that_is_not_hh_mm_is_refused_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv("CAREWATCH_API_SHIFT_STARTS", value)
    with pytest.raises(ValidationError, match="CAREWATCH_API_SHIFT_STARTS"):
        ApiSettings()
