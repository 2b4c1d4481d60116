from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from carewatch.alerts.enums import AlertKind, Severity
from carewatch.webhooks.enums import Channel, FollowUp


class QuietHours(BaseModel):
    start_hour: int = Field(ge=0, le=23, description="Local hour (in the subscription's time zone) they start.")
    end_hour: int = Field(ge=0, le=23, description="Local hour they end; below start_hour: the next day.")


class SubscriptionCreate(BaseModel):
    email: str | None = Field(
        default=None,
        max_length=254,
        description="An e-mail address, sent through the site's mail relay once its owner has confirmed it"
        " (a confirmation e-mail is sent now). Give this or url.",
    )
    url: str | None = Field(
        default=None,
        min_length=8,
        max_length=2000,
        pattern=r"^[A-Za-z][A-Za-z0-9+.-]*://",
        description="A webhook endpoint (http:// or https://: signed Standard Webhooks) or an Apprise URL"
        " (mailtos://, ntfys://, tgram://, pover://, …: a message to read). Give this or email.",
    )
    kinds: list[AlertKind] = Field(default_factory=list, max_length=16, description="Empty: every kind.")
    min_severity: Severity = Severity.INFO
    follow_ups: list[FollowUp] | None = Field(
        default=None,
        max_length=len(FollowUp),
        description="What is sent after an incident's first message (null: what matters to the owner: a"
        " relative everything but the staff's escalation steps, an admin everything).",
    )
    quiet_hours: QuietHours | None = Field(
        default=None, description="Everything but criticals waits for their end (null: none)."
    )
    timezone: str | None = Field(
        default=None, max_length=64, description="IANA zone of the quiet hours (null: the patient's)."
    )
    description: str = Field(default="", max_length=200)
    for_user_id: int | None = Field(
        default=None,
        ge=1,
        le=2**31 - 1,
        description="Admins: the relative (or admin) who owns it and sees it in their list (null: yourself).",
    )


class SubscriptionUpdate(BaseModel):
    description: str | None = Field(default=None, max_length=200)
    kinds: list[AlertKind] | None = Field(default=None, max_length=16)
    min_severity: Severity | None = None
    follow_ups: list[FollowUp] | None = Field(default=None, max_length=len(FollowUp))
    quiet_hours: QuietHours | None = Field(default=None, description="null (given): no quiet hours.")
    timezone: str | None = Field(default=None, max_length=64)
    paused: bool | None = Field(default=None, description="true: nothing new is sent, pending messages are dropped.")
    enabled: Literal[True] | None = Field(
        default=None,
        description="Re-enable a subscription disabled after failures or a revoked access (once restored).",
    )


class SubscriptionOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    channel: Channel
    url: str = Field(
        description="A webhook's URL; a channel's Apprise URL redacted (credentials masked); mailto: and the"
        " address of an e-mail subscription."
    )
    email: str | None = Field(default=None, description="The address of an e-mail subscription.")
    confirmed_at: datetime | None = Field(
        default=None, description="When its owner confirmed the address (null: not yet; nothing is sent before)."
    )
    confirmation_sent_at: datetime | None = Field(
        default=None, description="When the newest confirmation e-mail was sent (its link works for a while)."
    )
    owner_id: int | None = Field(description="Whose access to the patient governs delivery (null: the operator's).")
    owner_name: str | None = Field(
        default=None, description="The owner's display name (their role if they have none); null: the operator's."
    )
    kinds: list[str]
    min_severity: str
    follow_ups: list[str]
    paused: bool
    quiet_hours: QuietHours | None = None
    timezone: str
    description: str
    created_by: str
    created_at: datetime
    failing_since: datetime | None
    disabled_at: datetime | None
    disabled_reason: str | None
    secret_rotated_at: datetime | None
    previous_secret_expires_at: datetime | None = Field(
        description="Until then deliveries carry a second signature, made with the secret before the rotation."
    )


class SubscriptionCreated(SubscriptionOut):
    secret: str | None = Field(description="A webhook's whsec_… signing secret, shown only now; null for a channel.")


class SecretRotation(BaseModel):
    overlap_hours: float = Field(
        default=24.0,
        ge=0,
        le=24 * 7,
        allow_inf_nan=False,
        description="How long the old secret keeps signing beside the new one (0: not at all).",
    )


class AttemptOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    attempt: int
    started_at: datetime
    latency_ms: float
    status_code: int | None
    error: str | None
    response_head: str | None = Field(
        description="First bytes of the endpoint's answer, or what Apprise reported (admins only: null for others)."
    )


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


class MailRelayOut(BaseModel):
    """Whether the site can send e-mail (the relay's address and login are the operator's, never shown)."""

    configured: bool
    confirm_ttl_s: float = Field(description="How long the link of a confirmation e-mail works.")
