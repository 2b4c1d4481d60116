"""Every query of the webhooks domain.  Functions take an open session and never commit."""

from __future__ import annotations

import uuid
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import ColumnElement, CursorResult, delete, or_, select, update
from sqlalchemy.orm import Session

from carewatch.accounts.enums import Role
from carewatch.accounts.models import User
from carewatch.alerts.enums import Severity
from carewatch.alerts.models import Alert
from carewatch.errors import InputError
from carewatch.patients.models import PatientRelative
from carewatch.store.models import utcnow
from carewatch.webhooks.enums import IN_FLIGHT, Channel, DeliveryStatus, EventType, FollowUp
from carewatch.webhooks.models import WebhookAttempt, WebhookDelivery, WebhookSubscription


def subscriptions(
    session: Session, patient_ids: list[int] | None, owner_id: int | None = None
) -> list[WebhookSubscription]:
    q = select(WebhookSubscription).order_by(WebhookSubscription.id)
    if patient_ids is not None:
        q = q.where(WebhookSubscription.patient_id.in_(patient_ids))
    if owner_id is not None:
        q = q.where(WebhookSubscription.owner_id == owner_id)
    return list(session.scalars(q))


def subscriptions_created_by(session: Session, created_by: str) -> list[WebhookSubscription]:
    return list(session.scalars(select(WebhookSubscription).where(WebhookSubscription.created_by == created_by)))


def get_subscription(session: Session, subscription_id: int) -> WebhookSubscription | None:
    return session.get(WebhookSubscription, subscription_id)


def delete_subscription(session: Session, subscription_id: int) -> bool:
    """Delete a subscription with its deliveries and attempts (foreign keys cascade)."""
    deliveries = select(WebhookDelivery.id).where(WebhookDelivery.subscription_id == subscription_id)
    session.execute(delete(WebhookAttempt).where(WebhookAttempt.delivery_id.in_(deliveries)))
    session.execute(delete(WebhookDelivery).where(WebhookDelivery.subscription_id == subscription_id))
    result = session.execute(delete(WebhookSubscription).where(WebhookSubscription.id == subscription_id))
    return cast(CursorResult[Any], result).rowcount > 0


def recent_deliveries(
    session: Session, subscription_id: int, limit: int
) -> list[tuple[WebhookDelivery, list[WebhookAttempt]]]:
    """The subscription's newest deliveries with their attempts: ``[(delivery, [attempt, …]), …]``."""
    rows = list(
        session.scalars(
            select(WebhookDelivery)
            .where(WebhookDelivery.subscription_id == subscription_id)
            .order_by(WebhookDelivery.id.desc())
            .limit(limit)
        )
    )
    attempts: dict[int, list[WebhookAttempt]] = {d.id: [] for d in rows}
    if rows:
        for a in session.scalars(
            select(WebhookAttempt)
            .where(WebhookAttempt.delivery_id.in_(list(attempts)))
            .order_by(WebhookAttempt.delivery_id, WebhookAttempt.attempt)
        ):
            attempts[a.delivery_id].append(a)
    return [(d, attempts[d.id]) for d in rows]


def add_subscription(
    session: Session,
    patient_id: int,
    url: str,
    *,
    kinds: list[str],
    min_severity: str,
    secret_nonce: bytes,
    secret_ciphertext: bytes,
    channel: Channel = Channel.WEBHOOK,
    owner_id: int | None = None,
    follow_ups: list[str] | None = None,
    timezone: str = "UTC",
    quiet_hours: tuple[int, int] | None = None,
    description: str = "",
    created_by: str = "",
) -> WebhookSubscription:
    if min_severity not in tuple(Severity):
        raise InputError(f"unknown severity; choose one of {', '.join(Severity)}", field="min_severity")
    sub = WebhookSubscription(
        patient_id=patient_id,
        channel=channel,
        url=url,
        owner_id=owner_id,
        kinds=list(kinds),
        min_severity=min_severity,
        follow_ups=list(FollowUp) if follow_ups is None else list(follow_ups),
        timezone=timezone,
        quiet_start_hour=quiet_hours[0] if quiet_hours else None,
        quiet_end_hour=quiet_hours[1] if quiet_hours else None,
        secret_nonce=secret_nonce,
        secret_ciphertext=secret_ciphertext,
        description=description,
        created_by=created_by,
    )
    session.add(sub)
    session.flush()
    return sub


def _live() -> ColumnElement[bool]:
    """Enabled, not paused, and (an e-mail subscription) its address confirmed."""
    return (
        WebhookSubscription.disabled_at.is_(None)
        & WebhookSubscription.paused.is_(False)
        & ((WebhookSubscription.channel != Channel.EMAIL) | WebhookSubscription.confirmed_at.is_not(None))
    )


def matching_subscriptions(session: Session, alert: Alert) -> list[WebhookSubscription]:
    """Live, unpaused subscriptions of the alert's patient that want its kind and severity, of owners who
    still may."""
    rank = Severity(alert.severity).rank
    subs = session.scalars(
        select(WebhookSubscription)
        .where(WebhookSubscription.patient_id == alert.patient_id, _live())
        .order_by(WebhookSubscription.id)
    )
    return [
        s
        for s in subs
        if (not s.kinds or alert.kind in s.kinds)
        and Severity(s.min_severity).rank <= rank
        and owner_may_receive(session, s)
    ]


NEWS = (EventType.ALERT_CREATED, EventType.INCIDENT_UPDATED)
"""The events that tell a subscription of an alert (its follow-ups come after one of them)."""


def told_of_incident(session: Session, incident_id: int) -> set[int]:
    """The subscriptions told of an alert of the incident (news of it queued or sent, not cancelled)."""
    incident = select(Alert.id).where(Alert.incident_id == incident_id)
    return set(
        session.scalars(
            select(WebhookDelivery.subscription_id).where(
                WebhookDelivery.alert_id.in_(incident),
                WebhookDelivery.event_type.in_(NEWS),
                WebhookDelivery.status != DeliveryStatus.CANCELLED,
            )
        )
    )


def follow_up_subscriptions(session: Session, alert_id: int, event: EventType) -> list[WebhookSubscription]:
    """The live, unpaused subscriptions that want ``event`` as a follow-up of the alert: those told of it
    (its ``alert.created`` or ``incident.updated`` not cancelled) and not yet sent ``event``, of owners who
    still may."""
    sent = select(WebhookDelivery.subscription_id).where(
        WebhookDelivery.alert_id == alert_id,
        WebhookDelivery.event_type.in_(NEWS),
        WebhookDelivery.status != DeliveryStatus.CANCELLED,
    )
    done = select(WebhookDelivery.subscription_id).where(
        WebhookDelivery.alert_id == alert_id, WebhookDelivery.event_type == event
    )
    subs = session.scalars(
        select(WebhookSubscription)
        .where(WebhookSubscription.id.in_(sent), WebhookSubscription.id.not_in(done), _live())
        .order_by(WebhookSubscription.id)
    )
    wanted = FollowUp.of(event)
    return [s for s in subs if wanted in s.follow_ups and owner_may_receive(session, s)]


def first_body(session: Session, subscription_id: int, alert_id: int) -> str:
    """The body of the alert's news to the subscription (a follow-up exists only after it)."""
    return session.scalars(
        select(WebhookDelivery.body).where(
            WebhookDelivery.subscription_id == subscription_id,
            WebhookDelivery.alert_id == alert_id,
            WebhookDelivery.event_type.in_(NEWS),
        )
    ).one()


def owner_may_receive(session: Session, sub: WebhookSubscription) -> bool:
    """Whether the owner of ``sub`` may still receive its patient's alerts.

    An enabled admin, or an enabled relative linked to the patient; the
    operator's own subscriptions (no owner: CLI, demo) always.  Nurses
    cannot own one, so an owner demoted to nurse, disabled or unlinked may
    not: checked when an alert fans out and again before each send,
    whatever path revoked the access.
    """
    if sub.owner_id is None:
        return True
    user = session.get(User, sub.owner_id)
    if user is None or user.disabled_at is not None:
        return False
    if user.role == Role.ADMIN:
        return True
    return (
        user.role == Role.RELATIVE
        and session.scalar(
            select(PatientRelative.user_id).where(
                PatientRelative.patient_id == sub.patient_id, PatientRelative.user_id == user.id
            )
        )
        is not None
    )


def revoke_subscriptions(
    session: Session, owner_id: int, reason: str, *, patient_id: int | None = None, now: datetime | None = None
) -> int:
    """Disable the live subscriptions of ``owner_id`` (of one patient, or all) whose owner lost access,
    cancelling their pending deliveries; returns how many were disabled."""
    q = select(WebhookSubscription).where(
        WebhookSubscription.owner_id == owner_id, WebhookSubscription.disabled_at.is_(None)
    )
    if patient_id is not None:
        q = q.where(WebhookSubscription.patient_id == patient_id)
    now = now or utcnow()
    revoked = [sub for sub in session.scalars(q) if not owner_may_receive(session, sub)]
    for sub in revoked:
        disable_subscription(session, sub, f"access revoked: {reason}", now)
    return len(revoked)


def add_delivery(
    session: Session,
    subscription_id: int,
    alert_id: int | None,
    event_type: str,
    body: str,
    due_at: datetime,
    message_id: str | None = None,
) -> WebhookDelivery:
    d = WebhookDelivery(
        subscription_id=subscription_id,
        alert_id=alert_id,
        event_type=event_type,
        message_id=message_id or f"msg_{uuid.uuid4().hex}",
        body=body,
        status=DeliveryStatus.PENDING,
        next_attempt_at=due_at,
    )
    session.add(d)
    session.flush()
    return d


def claim_deliveries(session: Session, now: datetime, lease_s: float, limit: int) -> list[WebhookDelivery]:
    """Due deliveries (or ones whose sender died), leased to the caller; SKIP LOCKED on PostgreSQL."""
    rows = list(
        session.scalars(
            select(WebhookDelivery)
            .where(
                or_(
                    (WebhookDelivery.status == DeliveryStatus.PENDING) & (WebhookDelivery.next_attempt_at <= now),
                    (WebhookDelivery.status == DeliveryStatus.SENDING) & (WebhookDelivery.lease_until < now),
                )
            )
            .order_by(WebhookDelivery.next_attempt_at, WebhookDelivery.id)  # follow-ups after what they follow
            .limit(limit)
            .with_for_update(skip_locked=True)
        )
    )
    for d in rows:
        d.status, d.lease_until = DeliveryStatus.SENDING, now + timedelta(seconds=lease_s)
    session.flush()
    return rows


def record_attempt(
    session: Session,
    delivery: WebhookDelivery,
    *,
    started_at: datetime,
    latency_ms: float,
    status_code: int | None,
    error: str | None,
    response_head: str | None,
    worker: str,
) -> None:
    delivery.attempts += 1
    delivery.last_status_code = status_code
    session.add(
        WebhookAttempt(
            delivery_id=delivery.id,
            attempt=delivery.attempts,
            started_at=started_at,
            latency_ms=latency_ms,
            status_code=status_code,
            error=None if error is None else error[:500],
            response_head=None if response_head is None else response_head[:600],
            worker=worker,
        )
    )


def disable_subscription(session: Session, sub: WebhookSubscription, reason: str, now: datetime) -> int:
    """Disable an endpoint and cancel its pending deliveries; returns how many were cancelled."""
    sub.disabled_at, sub.disabled_reason = now, reason[:200]
    return cancel_in_flight(session, sub.id, now)


def cancel_in_flight(session: Session, subscription_id: int, now: datetime) -> int:
    """Cancel the subscription's deliveries not sent yet; returns how many."""
    result = session.execute(
        update(WebhookDelivery)
        .where(WebhookDelivery.subscription_id == subscription_id, WebhookDelivery.status.in_(IN_FLIGHT))
        .values(status=DeliveryStatus.CANCELLED, completed_at=now)
    )
    return cast(CursorResult[Any], result).rowcount


def attempts_of(session: Session, delivery_id: int) -> list[WebhookAttempt]:
    return list(
        session.scalars(
            select(WebhookAttempt).where(WebhookAttempt.delivery_id == delivery_id).order_by(WebhookAttempt.attempt)
        )
    )


def deliveries_of(session: Session, subscription_id: int) -> list[WebhookDelivery]:
    return list(
        session.scalars(
            select(WebhookDelivery)
            .where(WebhookDelivery.subscription_id == subscription_id)
            .order_by(WebhookDelivery.id)
        )
    )
