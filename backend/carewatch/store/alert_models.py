"""Tables of alerts and webhooks: alerts, their audit trail, snoozes,
webhook subscriptions, deliveries and every delivery attempt.

Webhook secrets are needed in plaintext to sign, so they cannot be hashed;
they are stored encrypted (AES-256-GCM under a key derived from the server
secret, see ``carewatch.alerts.secrets``) and shown once at creation.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, BigInteger, Float, ForeignKey, Index, Integer, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.store.models import Base, utcnow

SEVERITIES = {"info": 1, "warning": 2, "critical": 3}
ALERT_STATUSES = ("open", "acknowledged", "resolved")


class Alert(Base):
    """One episode of one kind for one patient, with its evidence and lifecycle.

    ``status`` is ``open`` → ``acknowledged`` → ``resolved``.  ``notify`` is
    false when the kind was snoozed for the patient when the alert was raised
    (it is recorded, but not delivered).
    """

    __tablename__ = "alerts"
    __table_args__ = (
        Index("ix_alerts_patient_kind_start", "patient_id", "kind", "start_at"),
        Index("ix_alerts_status", "status"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    severity: Mapped[str] = mapped_column(String(16))
    audience: Mapped[str] = mapped_column(String(16), default="relatives")
    status: Mapped[str] = mapped_column(String(16), default="open")
    start_at: Mapped[datetime]
    end_at: Mapped[datetime]
    summary: Mapped[str] = mapped_column(String(500))
    evidence: Mapped[dict[str, Any]]
    window_id: Mapped[int | None] = mapped_column(ForeignKey("analysis_windows.id", ondelete="SET NULL"))
    notify: Mapped[bool] = mapped_column(default=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    acknowledged_by: Mapped[str | None] = mapped_column(String(200))
    acknowledged_at: Mapped[datetime | None]
    acknowledge_note: Mapped[str | None] = mapped_column(String(2000))
    resolved_by: Mapped[str | None] = mapped_column(String(200))
    resolved_at: Mapped[datetime | None]
    resolve_note: Mapped[str | None] = mapped_column(String(2000))


class AlertAudit(Base):
    """Every change of an alert: who, when, what."""

    __tablename__ = "alert_audit"

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    alert_id: Mapped[int] = mapped_column(ForeignKey("alerts.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    actor: Mapped[str] = mapped_column(String(200))
    action: Mapped[str] = mapped_column(String(32))
    details: Mapped[dict[str, Any]]


class AlertSnooze(Base):
    """No notifications of ``kind`` for the patient until ``until``."""

    __tablename__ = "alert_snoozes"
    __table_args__ = (Index("ix_alert_snoozes_patient_kind", "patient_id", "kind"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    until: Mapped[datetime]
    created_by: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    note: Mapped[str | None] = mapped_column(String(2000))


class WebhookSubscription(Base):
    """A relative's endpoint for one patient's alerts of ``kinds`` at ``min_severity`` or above."""

    __tablename__ = "webhook_subscriptions"

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    url: Mapped[str] = mapped_column(String(2000))
    kinds: Mapped[list[Any]] = mapped_column(JSON)
    min_severity: Mapped[str] = mapped_column(String(16), default="info")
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
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime | None]
    lease_until: Mapped[datetime | None]
    last_status_code: Mapped[int | None] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    completed_at: Mapped[datetime | None]


class WebhookAttempt(Base):
    """One HTTP request of a delivery: status, latency and the first bytes of the answer."""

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
