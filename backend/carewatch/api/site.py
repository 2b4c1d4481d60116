"""``/site``: what every dashboard needs to know about the site (shift times, alarm and escalation timing)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, Field

from carewatch.accounts.dependencies import CurrentUser
from carewatch.api.deps import SettingsDep
from carewatch.api.problems import responses

router = APIRouter(tags=["site"])


class SiteOut(BaseModel):
    shift_starts: list[str] = Field(description="Local start times (HH:MM) of the shifts, in order.")
    alarm_repeat_s: float = Field(description="How often a critical alert's alarm repeats until acknowledged.")
    escalate_critical_after_s: float
    escalate_warning_after_s: float


@router.get("/site", response_model=SiteOut, responses=responses(401), summary="Shift times and alarm timing")
def site(user: CurrentUser, settings: SettingsDep) -> SiteOut:
    return SiteOut(
        shift_starts=settings.api.shift_starts,
        alarm_repeat_s=settings.api.alarm_repeat_s,
        escalate_critical_after_s=settings.alerts.escalate_critical_after_s,
        escalate_warning_after_s=settings.alerts.escalate_warning_after_s,
    )
