"""Rate limits of costly requests (``CAREWATCH_LIMITS_*``): PDF reports and test deliveries.

Each is counted per user and per patient over the last ``window_s``: a relative cannot keep Chromium
busy nor make the site send a stranger's endpoint a stream of test messages, and several accounts
together cannot do it to one patient's report either.
"""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class LimitSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CAREWATCH_LIMITS_", env_file=".env", extra="ignore")

    window_s: float = Field(
        default=60.0,
        gt=0,
        le=86400,
        description="Each limit below counts the uses of the last this many seconds (a sliding window).",
    )
    report_pdf_per_user: int = Field(
        default=6, ge=1, description="PDF reports one account may ask for in the window (HTML reports are not counted)."
    )
    report_pdf_per_patient: int = Field(
        default=12, ge=1, description="PDF reports of one patient in the window, whoever asks."
    )
    webhook_test_per_user: int = Field(
        default=5, ge=1, description="Test deliveries (POST /webhooks/{id}/test) one account may ask for in the window."
    )
    webhook_test_per_patient: int = Field(
        default=10, ge=1, description="Test deliveries to one patient's subscriptions in the window, whoever asks."
    )
