"""Delivery settings of webhooks and notification channels (``CAREWATCH_WEBHOOK_*``)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# Delay before each attempt, s: immediately, 5 s, 5 min, 30 min, 2 h, 5 h, 10 h, 10 h.
RETRY_SCHEDULE_S = (0.0, 5.0, 300.0, 1800.0, 7200.0, 18000.0, 36000.0, 36000.0)


class WebhookSettings(BaseSettings):
    """How webhooks and channels are delivered; every field is ``CAREWATCH_WEBHOOK_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_WEBHOOK_", env_file=".env", extra="ignore")

    timeout_s: float = Field(default=15.0, gt=0, description="Per-request timeout.")
    retry_schedule_s: tuple[float, ...] = Field(default=RETRY_SCHEDULE_S, description="Delay before each attempt.")
    jitter_fraction: float = Field(default=0.1, ge=0, le=0.5, description="Retries are delayed by ±this fraction.")
    disable_after_s: float = Field(default=5 * 86400.0, gt=0, description="An endpoint failing this long is disabled.")
    allow_private_targets: bool = Field(default=False, description="Allow loopback/private targets (tests, demo).")
    allow_unchecked_channels: bool = Field(
        default=False,
        description="Allow Apprise channels whose server CareWatch cannot check against the private-target rule.",
    )
    dashboard_url: str = Field(
        default="http://127.0.0.1:8000", description="The dashboard's address: base of the links in messages."
    )
    poll_s: float = Field(default=0.2, gt=0, description="How often due deliveries are looked for.")
    batch: int = Field(default=16, ge=1, description="Deliveries claimed at once.")
    concurrency: int = Field(default=8, ge=1, description="Deliveries sent at the same time.")
    response_head_bytes: int = Field(default=512, ge=0, description="Bytes of each response kept in the attempt log.")
