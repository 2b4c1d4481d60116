from __future__ import annotations

from datetime import datetime
from typing import Any
from zoneinfo import ZoneInfo, available_timezones

from pydantic import BaseModel, Field, field_validator

from carewatch.patients.enums import LiveState
from carewatch.signal.boards import BoardKind, HeadingSource

_ZONES = available_timezones() | {"UTC"}


def _zone(v: str | None) -> str | None:
    if v is not None and v not in _ZONES:
        raise ValueError("unknown IANA time zone")
    if v is not None:
        ZoneInfo(v)
    return v


class TodaySummary(BaseModel):
    day: str
    active_min: float
    still_min: float
    covered_min: float
    n_bouts: int
    distance_m: float
    night_active_min: float
    pattern_min: dict[str, float]


class BoardSummary(BaseModel):
    """A board the patient wears and what it can measure where it is worn."""

    serial_number: str
    kind: BoardKind
    mount: str = Field(description="foot (slipper) or body (clothing), from the board's calibration.")
    heading_source: HeadingSource = Field(description="gyro, pair, or none: without heading no shapes are shown.")
    measures: str = Field(description="What the board measures, in plain words.")


class LiveStatus(BaseModel):
    state: LiveState
    state_at: datetime | None = Field(description="End of the analysed window the state comes from.")
    last_frame_at: datetime | None
    devices: list[str]
    boards: list[BoardSummary] = Field(default_factory=list, description="The boards worn now and what each measures.")
    open_alerts: dict[str, int] = Field(description="Alerts not yet resolved, by severity.")
    unacknowledged_alerts: dict[str, int] = Field(description="Of those, the ones nobody acknowledged yet.")
    acknowledged_alerts: dict[str, int] = Field(description="Of those, the acknowledged ones.")
    today: TodaySummary | None


class PatientOut(BaseModel):
    id: int
    display_name: str
    timezone: str
    room: str
    notes: str
    created_at: datetime
    archived_at: datetime | None
    status: LiveStatus | None = None


class PatientCreate(BaseModel):
    display_name: str = Field(min_length=1, max_length=200)
    timezone: str = Field(default="UTC", max_length=64)
    room: str = Field(default="", max_length=64)
    notes: str = Field(default="", max_length=2000)

    _tz = field_validator("timezone")(_zone)


class PatientUpdate(BaseModel):
    display_name: str | None = Field(default=None, min_length=1, max_length=200)
    timezone: str | None = Field(default=None, max_length=64)
    room: str | None = Field(default=None, max_length=64)
    notes: str | None = Field(default=None, max_length=2000)

    _tz = field_validator("timezone")(_zone)


class PatientSettings(BaseModel):
    timezone: str
    overrides: dict[str, Any] = Field(description="Thresholds set for this patient.")
    thresholds: dict[str, Any] = Field(description="Effective thresholds (defaults with the overrides).")


class PatientSettingsUpdate(BaseModel):
    timezone: str | None = Field(default=None, max_length=64)
    overrides: dict[str, Any] | None = Field(
        default=None, description='Replaces the patient\'s overrides, e.g. {"night_hours": [22, 7]}.'
    )

    _tz = field_validator("timezone")(_zone)


class RelativeLink(BaseModel):
    relation: str = Field(default="", max_length=64)


class RelativeOut(BaseModel):
    user_id: int
    username: str
    display_name: str
    relation: str
