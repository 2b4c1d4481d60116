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


class SubscriptionCreated(SubscriptionOut):
    secret: str = Field(description="whsec_… signing secret; shown only now.")


class AttemptOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    attempt: int
    started_at: datetime
    latency_ms: float
    status_code: int | None
    error: str | None
    response_head: str | None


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
