"""Tables of the webhooks domain: subscriptions, deliveries and attempts."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    UniqueConstraint,
    false,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.alerts.enums import Severity
from carewatch.store.models import Base, utcnow
from carewatch.webhooks.enums import Channel, DeliveryStatus, FollowUp


class WebhookSubscription(Base):
    """Where one patient's alerts of ``kinds`` at ``min_severity`` or above go, for its owner.

    ``channel`` says how: a signed webhook to ``url``, an Apprise URL, whose
    credentials make it a secret: ``url`` then holds its redacted form and the
    whole URL is encrypted in ``secret_*`` (for a webhook they hold the signing
    secret), or an e-mail to ``email`` through the site's relay (``url`` is
    ``mailto:`` and the address; ``secret_*`` hold the key of its links' tokens),
    sent alerts only once ``confirmed_at`` is set.  ``owner_id`` is the account whose access to the patient governs
    delivery (None: the site's operator, CLI or demo); ``created_by`` who made it,
    e.g. an admin on a relative's behalf.
    """

    __tablename__ = "webhook_subscriptions"

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    channel: Mapped[str] = mapped_column(String(16), default=Channel.WEBHOOK, server_default=Channel.WEBHOOK)
    url: Mapped[str] = mapped_column(String(2000))
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    kinds: Mapped[list[Any]] = mapped_column(JSON)
    min_severity: Mapped[str] = mapped_column(String(16), default=Severity.INFO)
    follow_ups: Mapped[list[Any]] = mapped_column(JSON, default=lambda: list(FollowUp))
    paused: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    quiet_start_hour: Mapped[int | None] = mapped_column(Integer)
    """Quiet hours, local in ``timezone``: from this hour to ``quiet_end_hour`` only criticals are sent at once."""
    quiet_end_hour: Mapped[int | None] = mapped_column(Integer)
    timezone: Mapped[str] = mapped_column(String(64), default="UTC", server_default="UTC")
    secret_nonce: Mapped[bytes] = mapped_column(LargeBinary)
    secret_ciphertext: Mapped[bytes] = mapped_column(LargeBinary)
    previous_secret_nonce: Mapped[bytes | None] = mapped_column(LargeBinary)  # kept through a rotation's overlap
    previous_secret_ciphertext: Mapped[bytes | None] = mapped_column(LargeBinary)
    previous_secret_expires_at: Mapped[datetime | None]
    secret_rotated_at: Mapped[datetime | None]
    description: Mapped[str] = mapped_column(String(200), default="")
    created_by: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    failing_since: Mapped[datetime | None]
    disabled_at: Mapped[datetime | None]
    disabled_reason: Mapped[str | None] = mapped_column(String(200))
    email: Mapped[str | None] = mapped_column(String(254))
    """The address of an e-mail subscription."""
    confirmed_at: Mapped[datetime | None]
    """When the owner of ``email`` followed the link of the confirmation e-mail (None: not yet)."""
    confirmation_sent_at: Mapped[datetime | None]
    """When the newest confirmation e-mail was queued; its link is void once this changes."""


class WebhookDelivery(Base):
    """One message to one endpoint; retried until it succeeds or the schedule ends.

    ``body`` is the exact JSON sent on every attempt; ``message_id`` is the
    ``webhook-id`` header, the same on retries so receivers can deduplicate.
    """

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        UniqueConstraint("subscription_id", "alert_id", "event_type", name="uq_webhook_deliveries_sub_alert_event"),
        Index("ix_webhook_deliveries_due", "status", "next_attempt_at"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    subscription_id: Mapped[int] = mapped_column(ForeignKey("webhook_subscriptions.id", ondelete="CASCADE"), index=True)
    alert_id: Mapped[int | None] = mapped_column(ForeignKey("alerts.id", ondelete="CASCADE"))
    event_type: Mapped[str] = mapped_column(String(64))
    message_id: Mapped[str] = mapped_column(String(64), unique=True)
    body: Mapped[str] = mapped_column(String)
    status: Mapped[str] = mapped_column(String(16), default=DeliveryStatus.PENDING)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime | None]
    lease_until: Mapped[datetime | None]
    last_status_code: Mapped[int | None] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    completed_at: Mapped[datetime | None]


class WebhookAttempt(Base):
    """One try at a delivery: the HTTP status, latency and first bytes of the answer (a webhook) or what
    Apprise reported (a channel)."""

    __tablename__ = "webhook_attempts"

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    delivery_id: Mapped[int] = mapped_column(ForeignKey("webhook_deliveries.id", ondelete="CASCADE"), index=True)
    attempt: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime]
    latency_ms: Mapped[float] = mapped_column(Float)
    status_code: Mapped[int | None] = mapped_column(Integer)
    error: Mapped[str | None] = mapped_column(String(500))
    response_head: Mapped[str | None] = mapped_column(String(600))
    worker: Mapped[str] = mapped_column(String(64), default="")
