from __future__ import annotations

from datetime import date

from pydantic import BaseModel, Field


class DigestDayOut(BaseModel):
    day: date
    active_min: float
    night_active_min: float


class DigestAlertOut(BaseModel):
    headline: str
    what_was_done: str


class DigestOut(BaseModel):
    sentences: list[str] = Field(description="Today, last night and today's alerts in plain words.")
    week: list[DigestDayOut] = Field(description="The patient's last seven days, oldest first.")
    alerts: list[DigestAlertOut] = Field(description="Today's alerts and what the care staff did.")
