"""SQL of alerts and webhooks: raising and merging alerts, lifecycle, audit,
snoozes, subscriptions, deliveries and attempts.

Functions take an open session and leave committing to the caller.  Alert
creation locks the patient row (PostgreSQL; SQLite holds its write lock), so
two workers analysing neighbouring windows of one patient cannot both
create an alert for the same episode.
"""

from __future__ import annotations

import uuid
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from carewatch.behaviour.rules import Candidate
from carewatch.errors import InputError
from carewatch.store.alert_models import (
    SEVERITIES,
    Alert,
    AlertAudit,
    AlertSnooze,
    WebhookAttempt,
    WebhookDelivery,
    WebhookSubscription,
)
from carewatch.store.analysis import device_assignments, patient_at
from carewatch.store.account_models import PatientRelative, User
from carewatch.store.analysis_models import AnalysisWindow
from carewatch.store.models import Patient, utcnow

SYSTEM = "system"
OPERATOR_CREATORS = ("", "cli", "demo")  # made by the site's operator (CLI, demo), owned by no account


def audit(session: Session, alert_id: int, actor: str, action: str, **details: Any) -> None:
    session.add(AlertAudit(alert_id=alert_id, actor=actor, action=action, details=details))


def active_snooze(session: Session, patient_id: int, kind: str, at: datetime) -> AlertSnooze | None:
    return session.scalar(
        select(AlertSnooze)
        .where(AlertSnooze.patient_id == patient_id, AlertSnooze.kind == kind, AlertSnooze.until > at)
        .order_by(AlertSnooze.until.desc())
        .limit(1)
    )


def _same_episode(session: Session, patient_id: int, c: Candidate) -> Alert | None:
    q = select(Alert).where(Alert.patient_id == patient_id, Alert.kind == c.kind)
    if c.merge_gap_s == float("inf"):
        q = q.where(Alert.status != "resolved")
    else:
        gap = timedelta(seconds=c.merge_gap_s)
        q = q.where(Alert.start_at <= c.end_at + gap, Alert.end_at >= c.start_at - gap)
    return session.scalar(q.order_by(Alert.start_at.desc()).limit(1))


def raise_alert(
    session: Session, patient_id: int, c: Candidate, *, window_id: int | None = None, actor: str = SYSTEM,
    now: datetime | None = None,
) -> tuple[Alert, bool]:
    """Create an alert for ``c``, or merge it into the alert of the same episode.

    Returns the alert and whether it was created.  An episode is the same
    when an alert of the kind and patient lies within ``c.merge_gap_s`` of
    the candidate's span (any status: a re-analysed window never re-raises
    a resolved fall), or, for an infinite gap, when one is not resolved.
    """
    now = now or utcnow()
    session.scalars(select(Patient.id).where(Patient.id == patient_id).with_for_update()).one()
    alert = _same_episode(session, patient_id, c)
    if alert is not None:
        start, end = min(alert.start_at, c.start_at), max(alert.end_at, c.end_at)
        evidence = {**alert.evidence, **c.evidence}
        windows = sorted(set(alert.evidence.get("windows", [])) | ({window_id} if window_id else set()))
        if windows:
            evidence["windows"] = windows
        if (start, end) != (alert.start_at, alert.end_at) or evidence != alert.evidence:
            alert.start_at, alert.end_at, alert.evidence = start, end, evidence
            alert.summary, alert.updated_at = c.summary[:500], now
            audit(session, alert.id, actor, "updated", start_at=start.isoformat(), end_at=end.isoformat())
        return alert, False
    snooze = active_snooze(session, patient_id, c.kind, now)
    evidence = dict(c.evidence)
    if window_id:
        evidence["windows"] = [window_id]
    alert = Alert(
        patient_id=patient_id, kind=c.kind, severity=c.severity, audience=c.audience, status="open",
        start_at=c.start_at, end_at=c.end_at, summary=c.summary[:500], evidence=evidence, window_id=window_id,
        notify=snooze is None, created_at=now, updated_at=now,
    )
    session.add(alert)
    session.flush()
    audit(session, alert.id, actor, "created", kind=c.kind, severity=c.severity,
          snoozed_until=snooze.until.isoformat() if snooze else None)
    return alert, True


def acknowledge(session: Session, alert_id: int, actor: str, note: str | None = None) -> Alert:
    """open → acknowledged (who, when, note)."""
    alert = session.scalars(select(Alert).where(Alert.id == alert_id).with_for_update()).one_or_none()
    if alert is None:
        raise InputError("no such alert", field="alert_id")
    if alert.status != "open":
        raise InputError(f"alert is {alert.status}, only open alerts can be acknowledged", field="status")
    now = utcnow()
    alert.status, alert.acknowledged_by, alert.acknowledged_at = "acknowledged", actor, now
    alert.acknowledge_note, alert.updated_at = note, now
    audit(session, alert.id, actor, "acknowledged", note=note)
    return alert


def resolve(session: Session, alert_id: int, actor: str, note: str | None = None) -> Alert:
    """open or acknowledged → resolved."""
    alert = session.scalars(select(Alert).where(Alert.id == alert_id).with_for_update()).one_or_none()
    if alert is None:
        raise InputError("no such alert", field="alert_id")
    if alert.status == "resolved":
        raise InputError("alert is already resolved", field="status")
    now = utcnow()
    alert.status, alert.resolved_by, alert.resolved_at, alert.resolve_note, alert.updated_at = (
        "resolved", actor, now, note, now)
    audit(session, alert.id, actor, "resolved", note=note)
    return alert


def withdraw_misattributed(session: Session, device_id: int, since: datetime, now: datetime) -> list[Alert]:
    """Resolve the alerts raised from the board's frames since ``since`` for a patient who did not wear it.

    Call after the board's assignments from ``since`` on were corrected (in
    the same transaction).  An alert is the board's when the window that
    raised it is the board's, or, for a fast-path fall, when its evidence
    names the board; it is misattributed when, under the assignments as they
    are now, its patient did not wear the board when it started.  An episode
    that began before ``since`` stays with who wore the board then.  Returns
    the withdrawn alerts; each gets a ``withdrawn`` audit entry.
    """
    boards_windows = select(AnalysisWindow.id).where(AnalysisWindow.device_id == device_id,
                                                     AnalysisWindow.end_at > since)
    candidates = [a for a in session.scalars(
        select(Alert).where(Alert.status != "resolved", Alert.start_at >= since,
                            Alert.window_id.in_(boards_windows)
                            | (Alert.window_id.is_(None) & (Alert.kind == "fall")))
        .order_by(Alert.id).with_for_update())
        if a.window_id is not None or a.evidence.get("device_id") == device_id]
    if not candidates:
        return []
    latest = max(a.start_at for a in candidates) + timedelta(seconds=1)
    assignments = device_assignments(session, {device_id}, since, latest).get(device_id, [])
    withdrawn = []
    for alert in candidates:
        if patient_at(assignments, alert.start_at) == alert.patient_id:
            continue
        alert.status, alert.resolved_by, alert.resolved_at, alert.updated_at = "resolved", SYSTEM, now, now
        alert.resolve_note = "withdrawn: the board's assignment was corrected; this patient did not wear it then"
        audit(session, alert.id, SYSTEM, "withdrawn", device_id=device_id, since=since.isoformat())
        withdrawn.append(alert)
    return withdrawn


def notified_subscriptions(session: Session, alert_id: int, event_type: str) -> list[WebhookSubscription]:
    """The live subscriptions that were sent the alert as ``event_type``, oldest first."""
    sent = select(WebhookDelivery.subscription_id).where(WebhookDelivery.alert_id == alert_id,
                                                        WebhookDelivery.event_type == event_type)
    return list(session.scalars(select(WebhookSubscription).where(
        WebhookSubscription.id.in_(sent), WebhookSubscription.disabled_at.is_(None)).order_by(WebhookSubscription.id)))


def snooze(session: Session, patient_id: int, kind: str, until: datetime, actor: str,
           note: str | None = None) -> AlertSnooze:
    """No notifications of ``kind`` for the patient until ``until`` (alerts are still recorded)."""
    s = AlertSnooze(patient_id=patient_id, kind=kind, until=until, created_by=actor, note=note)
    session.add(s)
    session.flush()
    for alert in session.scalars(
        select(Alert).where(Alert.patient_id == patient_id, Alert.kind == kind, Alert.status != "resolved")
    ):
        audit(session, alert.id, actor, "snoozed", until=until.isoformat(), note=note)
    return s


def audit_trail(session: Session, alert_id: int) -> list[AlertAudit]:
    return list(session.scalars(select(AlertAudit).where(AlertAudit.alert_id == alert_id).order_by(AlertAudit.id)))


def list_alerts(session: Session, patient_id: int | None = None, status: str | None = None,
                kind: str | None = None) -> list[Alert]:
    q = select(Alert)
    if patient_id is not None:
        q = q.where(Alert.patient_id == patient_id)
    if status is not None:
        q = q.where(Alert.status == status)
    if kind is not None:
        q = q.where(Alert.kind == kind)
    return list(session.scalars(q.order_by(Alert.start_at)))


# --- webhook subscriptions -------------------------------------------------------------------


def add_subscription(session: Session, patient_id: int, url: str, *, kinds: list[str], min_severity: str,
                     secret_nonce: bytes, secret_ciphertext: bytes, description: str = "",
                     created_by: str = "") -> WebhookSubscription:
    if min_severity not in SEVERITIES:
        raise InputError(f"unknown severity; choose one of {', '.join(SEVERITIES)}", field="min_severity")
    sub = WebhookSubscription(
        patient_id=patient_id, url=url, kinds=list(kinds), min_severity=min_severity, secret_nonce=secret_nonce,
        secret_ciphertext=secret_ciphertext, description=description, created_by=created_by,
    )
    session.add(sub)
    session.flush()
    return sub


def matching_subscriptions(session: Session, alert: Alert) -> list[WebhookSubscription]:
    """Live subscriptions of the alert's patient that want its kind and severity, of owners who still may."""
    rank = SEVERITIES[alert.severity]
    subs = session.scalars(
        select(WebhookSubscription).where(
            WebhookSubscription.patient_id == alert.patient_id, WebhookSubscription.disabled_at.is_(None)
        )
    )
    return [s for s in subs if (not s.kinds or alert.kind in s.kinds) and SEVERITIES[s.min_severity] <= rank
            and owner_may_receive(session, s)]


def owner_may_receive(session: Session, sub: WebhookSubscription) -> bool:
    """Whether the account that made ``sub`` may still receive its patient's alerts.

    An enabled admin, or an enabled relative linked to the patient; the
    operator's own subscriptions (:data:`OPERATOR_CREATORS`) always.  Nurses
    cannot subscribe, so a creator demoted to nurse, disabled, unlinked or
    gone may not: checked when an alert fans out and again before each send,
    whatever path revoked the access.
    """
    if sub.created_by in OPERATOR_CREATORS:
        return True
    user = session.scalar(select(User).where(User.username == sub.created_by))
    if user is None or user.disabled_at is not None:
        return False
    if user.role == "admin":
        return True
    return user.role == "relative" and session.scalar(select(PatientRelative.user_id).where(
        PatientRelative.patient_id == sub.patient_id, PatientRelative.user_id == user.id)) is not None


def revoke_subscriptions(session: Session, username: str, reason: str, *, patient_id: int | None = None,
                         now: datetime | None = None) -> int:
    """Disable the live subscriptions ``username`` made (of one patient, or all) whose owner lost access,
    cancelling their pending deliveries; returns how many were disabled."""
    q = select(WebhookSubscription).where(WebhookSubscription.created_by == username,
                                          WebhookSubscription.disabled_at.is_(None))
    if patient_id is not None:
        q = q.where(WebhookSubscription.patient_id == patient_id)
    now = now or utcnow()
    revoked = [sub for sub in session.scalars(q) if not owner_may_receive(session, sub)]
    for sub in revoked:
        disable_subscription(session, sub, f"access revoked: {reason}", now)
    return len(revoked)


def add_delivery(session: Session, subscription_id: int, alert_id: int | None, event_type: str, body: str,
                 due_at: datetime, message_id: str | None = None) -> WebhookDelivery:
    d = WebhookDelivery(
        subscription_id=subscription_id, alert_id=alert_id, event_type=event_type,
        message_id=message_id or f"msg_{uuid.uuid4().hex}", body=body, status="pending", next_attempt_at=due_at,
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
                    (WebhookDelivery.status == "pending") & (WebhookDelivery.next_attempt_at <= now),
                    (WebhookDelivery.status == "sending") & (WebhookDelivery.lease_until < now),
                )
            )
            .order_by(WebhookDelivery.next_attempt_at)
            .limit(limit)
            .with_for_update(skip_locked=True)
        )
    )
    for d in rows:
        d.status, d.lease_until = "sending", now + timedelta(seconds=lease_s)
    session.flush()
    return rows


def record_attempt(session: Session, delivery: WebhookDelivery, *, started_at: datetime, latency_ms: float,
                   status_code: int | None, error: str | None, response_head: str | None, worker: str) -> None:
    delivery.attempts += 1
    delivery.last_status_code = status_code
    session.add(WebhookAttempt(
        delivery_id=delivery.id, attempt=delivery.attempts, started_at=started_at, latency_ms=latency_ms,
        status_code=status_code, error=None if error is None else error[:500],
        response_head=None if response_head is None else response_head[:600], worker=worker,
    ))


def disable_subscription(session: Session, sub: WebhookSubscription, reason: str, now: datetime) -> int:
    """Disable an endpoint and cancel its pending deliveries; returns how many were cancelled."""
    sub.disabled_at, sub.disabled_reason = now, reason[:200]
    result = session.execute(
        update(WebhookDelivery)
        .where(WebhookDelivery.subscription_id == sub.id, WebhookDelivery.status.in_(("pending", "sending")))
        .values(status="cancelled", completed_at=now)
    )
    return result.rowcount


def attempts_of(session: Session, delivery_id: int) -> list[WebhookAttempt]:
    return list(session.scalars(
        select(WebhookAttempt).where(WebhookAttempt.delivery_id == delivery_id).order_by(WebhookAttempt.attempt)))


def deliveries_of(session: Session, subscription_id: int) -> list[WebhookDelivery]:
    return list(session.scalars(
        select(WebhookDelivery).where(WebhookDelivery.subscription_id == subscription_id).order_by(WebhookDelivery.id)))
