"""The one time domain of CareWatch: every time or date a client sends lies in 2000 … 2100.

No board, gateway or caregiver has a reason to name a time outside it, and inside it
every computation (a day before, a month after, conversion to any UTC offset, epoch
seconds, sequence numbers at any sampling rate) stays far from the limits of Python's
``datetime`` (years 1 … 9999), of 64-bit integers and of the databases.  So every API
query parameter and body field that takes a time uses :data:`BoundedDatetime` (or
:data:`BoundedDate`), and the ingest decoders refuse block times outside it: a bad
value is a 4xx naming the field, never an ``OverflowError`` turned 500.
"""

from __future__ import annotations

from datetime import UTC, date, datetime
from typing import Annotated

from pydantic import AfterValidator, AwareDatetime, TypeAdapter, ValidationError, WithJsonSchema

EARLIEST = datetime(2000, 1, 1, tzinfo=UTC)
LATEST = datetime(2100, 1, 1, tzinfo=UTC)
EARLIEST_DAY = EARLIEST.date()
LATEST_DAY = LATEST.date()
RANGE_TEXT = "2000-01-01T00:00:00Z … 2100-01-01T00:00:00Z"


class TimeOutOfRange(ValueError):
    """A time outside :data:`EARLIEST` … :data:`LATEST` (or without a UTC offset)."""


def check_datetime(value: datetime) -> datetime:
    """``value`` unchanged when it has a UTC offset and lies in the domain; :class:`TimeOutOfRange` otherwise."""
    if value.tzinfo is None or value.utcoffset() is None:
        raise TimeOutOfRange("needs a UTC offset, e.g. 2026-01-01T00:00:00Z")
    try:
        utc = value.astimezone(UTC)
    except (OverflowError, ValueError):  # 0001-01-01T00:00:00+01:00 is in year 0 in UTC
        raise TimeOutOfRange(f"must lie within {RANGE_TEXT}") from None
    if not EARLIEST <= utc <= LATEST:
        raise TimeOutOfRange(f"must lie within {RANGE_TEXT}")
    return value


def check_date(value: date) -> date:
    if not EARLIEST_DAY <= value <= LATEST_DAY:
        raise TimeOutOfRange(f"must lie within {EARLIEST_DAY} … {LATEST_DAY}")
    return value


BoundedDatetime = Annotated[AwareDatetime, AfterValidator(check_datetime)]
"""An ISO 8601 time with a UTC offset in 2000 … 2100 (or epoch seconds, as pydantic reads them)."""

BoundedDate = Annotated[date, AfterValidator(check_date)]
"""A calendar day in 2000-01-01 … 2100-01-01."""

_ADAPTER = TypeAdapter(BoundedDatetime)


def _check_text(value: str) -> str:
    try:
        return _ADAPTER.validate_python(value).isoformat()
    except ValidationError as exc:
        raise ValueError(exc.errors()[0]["msg"].removeprefix("Value error, ")) from None


BoundedDatetimeText = Annotated[
    str, AfterValidator(_check_text), WithJsonSchema({"type": "string", "format": "date-time"})
]
""":data:`BoundedDatetime` for a route that parses the text itself: validated the same way, passed on as
``isoformat()`` text (``Z`` spelt ``+00:00``)."""
