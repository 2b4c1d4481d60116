from __future__ import annotations

from datetime import date, datetime

from pydantic import BaseModel, Field

from carewatch.reports.enums import NightCoverage


class DigestDayOut(BaseModel):
    day: date
    active_min: float
    night_active_min: float


class DigestAlertOut(BaseModel):
    headline: str
    what_was_done: str


class DigestNightOut(BaseModel):
    start_at: datetime = Field(description="Start of the night: the patient's night hours, in the patient's zone.")
    end_at: datetime
    so_far: bool = Field(description="The night is going on now (its figures run to now); false: the last one.")
    coverage: NightCoverage = Field(
        description="full: observed (so far) but for gaps under a tenth of it; partial: only part; none: no data."
    )
    observed_min: float = Field(description="Minutes of the night the boards observed.")
    observed_from: datetime | None = Field(description="Start of the first observed minute of the night.")
    observed_until: datetime | None = Field(description="End of the last observed minute of the night.")
    up_min: float | None = Field(description="Minutes on the move in the observed part; null without data.")


class DigestOut(BaseModel):
    sentences: list[str] = Field(description="Today, the night (the current or the last) and today's alerts.")
    night: DigestNightOut = Field(description="The night the sentence about the night is about.")
    week: list[DigestDayOut] = Field(description="The patient's last seven days, oldest first.")
    alerts: list[DigestAlertOut] = Field(description="Today's alerts and what the care staff did.")
