"""Alarm management settings (``CAREWATCH_ALERTS_*``): escalation of unacknowledged alerts."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class AlertSettings(BaseSettings):
    """Site-wide alarm rules; every field is ``CAREWATCH_ALERTS_<NAME>`` (per-patient thresholds are rules')."""

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_ALERTS_", env_file=".env", extra="ignore")

    escalate_critical_after_s: float = Field(
        default=300.0,
        gt=0,
        description="An unacknowledged critical alert is re-notified to all staff after this, then to the admins "
        "after as long again.",
    )
    escalate_warning_after_s: float = Field(default=1800.0, gt=0, description="The same for an unacknowledged warning.")
