"""Quiet hours of a subscription: from ``start_hour`` to ``end_hour`` local time in its zone, messages
wait for the end of them, unless their alert is critical.  22 → 7 spans midnight; 13 → 15 does not."""

from __future__ import annotations

from datetime import UTC, datetime, time, timedelta
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from carewatch.errors import InputError


def zone(name: str) -> ZoneInfo:
    """The IANA zone ``name``; :class:`InputError` for one that is not known."""
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError):
        raise InputError(f"unknown IANA time zone {name!r}", field="timezone") from None


def checked(start_hour: int, end_hour: int) -> tuple[int, int]:
    if not (0 <= start_hour <= 23 and 0 <= end_hour <= 23):
        raise InputError("quiet hours are whole hours from 0 to 23", field="quiet_hours")
    if start_hour == end_hour:
        raise InputError("quiet hours must start and end at different hours", field="quiet_hours")
    return start_hour, end_hour


def release_at(now: datetime, *, start_hour: int, end_hour: int, timezone: str) -> datetime | None:
    """When a message queued at ``now`` may go: the end of the quiet hours ``now`` lies in, or None when
    it lies in none."""
    tz = zone(timezone)
    local = now.astimezone(tz)
    if start_hour < end_hour:
        quiet, ends_tomorrow = start_hour <= local.hour < end_hour, False
    else:
        quiet, ends_tomorrow = local.hour >= start_hour or local.hour < end_hour, local.hour >= start_hour
    if not quiet:
        return None
    day = local.date() + timedelta(days=1 if ends_tomorrow else 0)
    return datetime.combine(day, time(end_hour), tzinfo=tz).astimezone(UTC)
