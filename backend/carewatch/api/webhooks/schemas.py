from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field

from carewatch.api.alerts.schemas import Kind, Severity


class SubscriptionCreate(BaseModel):
    url: str = Field(min_length=8, max_length=2000, pattern=r"^https?://")
    kinds: list[Kind] = Field(default_factory=list, max_length=16, description="Empty: every kind.")
    min_severity: Severity = "info"
    description: str = Field(default="", max_length=200)


class SubscriptionOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    url: str
    kinds: list[str]
    min_severity: str
    description: str
    created_by: str
    created_at: datetime
    failing_since: datetime | None
    disabled_at: datetime | None
    disabled_reason: str | None
    secret_rotated_at: datetime | None
    previous_secret_expires_at: datetime | None = Field(
        description="Until then deliveries carry a second signature, made with the secret before the rotation.")


class SubscriptionCreated(SubscriptionOut):
    secret: str = Field(description="whsec_… signing secret; shown only now.")


class SecretRotation(BaseModel):
    overlap_hours: float = Field(default=24.0, ge=0, le=24 * 7, allow_inf_nan=False,
                                 description="How long the old secret keeps signing beside the new one (0: not at all).")


class AttemptOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    attempt: int
    started_at: datetime
    latency_ms: float
    status_code: int | None
    error: str | None
    response_head: str | None = Field(description="First bytes of the endpoint's answer (admins only: null for others).")


class DeliveryOut(BaseModel):
    id: int
    alert_id: int | None
    event_type: str
    message_id: str
    status: str
    attempts: int
    next_attempt_at: datetime | None
    last_status_code: int | None
    created_at: datetime
    completed_at: datetime | None
    log: list[AttemptOut]


class TestSent(BaseModel):
    delivery_id: int
