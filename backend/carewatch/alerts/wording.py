"""Alerts in plain words for people: the staff's banner and lists, the relatives' messages.

Times are the patient's local time with the zone named, since a nurse on a night shift and a
relative abroad must read the same moment the same way.
"""

from __future__ import annotations

from datetime import datetime
from zoneinfo import ZoneInfo

from carewatch.alerts.enums import AlertKind

EVENT_WORDS: dict[str, str] = {
    AlertKind.FALL: "possible fall",
    AlertKind.NO_SIGNAL_AFTER_FALL: "no signal from the board after a fall",
    AlertKind.WANDERING: "walking about restlessly",
    AlertKind.INACTIVITY: "no movement for a long time",
    AlertKind.NIGHT_ACTIVITY: "up and about at night",
    AlertKind.UNUSUAL_ACTIVITY: "unusual amount of activity",
    AlertKind.SENSOR_OFFLINE: "the board has stopped sending",
    AlertKind.CALIBRATION_DRIFT: "the board needs calibrating",
    AlertKind.WEBHOOK_DISABLED: "a notification channel was switched off after failures",
}


def event_words(kind: str) -> str:
    return EVENT_WORDS.get(kind, kind.replace("_", " "))


def local_time(at: datetime, timezone: str) -> str:
    """``22:37 Europe/London`` (``22:37 UTC`` for an unknown zone)."""
    try:
        zone = ZoneInfo(timezone)
    except (KeyError, ValueError):
        zone, timezone = ZoneInfo("UTC"), "UTC"
    return f"{at.astimezone(zone):%H:%M} {timezone}"


def who(name: str, room: str) -> str:
    """``Bert Bloggs, room 2``; a room written as "Room 2" (or "Garden room") is not prefixed again."""
    if not room:
        return name
    return f"{name}, {room}" if "room" in room.lower() else f"{name}, room {room}"


def headline(*, kind: str, start_at: datetime, patient_name: str, room: str, timezone: str) -> str:
    """``Bert Bloggs, room 2: possible fall at 22:37 Europe/London``."""
    return f"{who(patient_name, room)}: {event_words(kind)} at {local_time(start_at, timezone)}"


ROLE_WORDS: dict[str, str] = {"admin": "an administrator", "nurse": "a nurse"}


def person(display_name: str, role: str) -> str:
    """``Nina Nurse (nurse)``, or ``a nurse`` without a display name: never the username, which is a login."""
    return f"{display_name} ({role})" if display_name else ROLE_WORDS.get(role, "a member of staff")


def minutes(seconds: float) -> str:
    """``1 minute``, ``35 minutes``."""
    n = max(1, round(seconds / 60))
    return f"{n} minute" + ("" if n == 1 else "s")


def capitalised(text: str) -> str:
    return text[:1].upper() + text[1:]
