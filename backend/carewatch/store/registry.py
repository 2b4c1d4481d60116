"""SQL of the API's admin side: patients, devices, assignments, API keys,
calibration versions and re-queueing analysis windows after a recalibration.

Builds on ``store.queries`` (issue 3) and the worker's tables (issue 4).
Functions take an open session and leave committing to the caller.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from carewatch.store.account_models import PatientRelative
from carewatch.store.analysis_models import AnalysisWindow
from carewatch.store.models import ApiKey, Calibration, Device, DeviceAssignment, IngestGap, Patient


def list_patients(session: Session, *, ids: set[int] | None = None, include_archived: bool = False
                  ) -> list[Patient]:
    q = select(Patient).order_by(Patient.id)
    if ids is not None:
        q = q.where(Patient.id.in_(sorted(ids)))
    if not include_archived:
        q = q.where(Patient.archived_at.is_(None))
    return list(session.scalars(q))


def list_patients_of_relative(session: Session, user_id: int, include_archived: bool = False) -> list[Patient]:
    q = (select(Patient).join(PatientRelative, PatientRelative.patient_id == Patient.id)
         .where(PatientRelative.user_id == user_id).order_by(Patient.id))
    if not include_archived:
        q = q.where(Patient.archived_at.is_(None))
    return list(session.scalars(q))


def get_patient(session: Session, patient_id: int) -> Patient | None:
    return session.get(Patient, patient_id)


def get_device(session: Session, device_id: int) -> Device | None:
    return session.get(Device, device_id)


def device_by_serial_or_radio(session: Session, serial_number: str, radio_id: int) -> Device | None:
    return session.scalar(select(Device).where((Device.serial_number == serial_number) | (Device.radio_id == radio_id)))


def list_devices(session: Session) -> list[Device]:
    return list(session.scalars(select(Device).order_by(Device.id)))


def current_assignments(session: Session, device_ids: list[int] | None = None) -> dict[int, DeviceAssignment]:
    """Open assignment per device."""
    q = select(DeviceAssignment).where(DeviceAssignment.end_at.is_(None))
    if device_ids is not None:
        q = q.where(DeviceAssignment.device_id.in_(device_ids))
    return {a.device_id: a for a in session.scalars(q)}


def assignments_of_device(session: Session, device_id: int) -> list[DeviceAssignment]:
    return list(session.scalars(select(DeviceAssignment).where(DeviceAssignment.device_id == device_id)
                                .order_by(DeviceAssignment.start_at)))


def end_assignment(session: Session, device_id: int, at: datetime) -> int:
    return session.execute(update(DeviceAssignment).where(
        DeviceAssignment.device_id == device_id, DeviceAssignment.end_at.is_(None),
        DeviceAssignment.start_at <= at).values(end_at=at)).rowcount


def latest_assignment_start(session: Session, device_id: int) -> datetime | None:
    return session.scalar(select(func.max(DeviceAssignment.start_at)).where(DeviceAssignment.device_id == device_id))


def gap_totals(session: Session, device_id: int) -> tuple[int, int]:
    """(number of gaps, frames missing) of a board."""
    n, missing = session.execute(select(func.count(IngestGap.id),
                                        func.coalesce(func.sum(IngestGap.end_seq - IngestGap.start_seq), 0))
                                 .where(IngestGap.device_id == device_id)).one()
    return int(n), int(missing)


def api_keys(session: Session, device_id: int | None = None, *, gateway: bool = False) -> list[ApiKey]:
    q = select(ApiKey).order_by(ApiKey.id)
    q = q.where(ApiKey.device_id.is_(None)) if gateway else q.where(ApiKey.device_id == device_id)
    return list(session.scalars(q))


def calibration_version(session: Session, device_id: int, version: int) -> Calibration | None:
    return session.scalar(select(Calibration).where(Calibration.device_id == device_id,
                                                    Calibration.version == version))


def requeue_windows(session: Session, device_id: int, since: datetime, now: datetime) -> int:
    """Put the board's windows ending after ``since`` back in the queue; returns how many.

    ``revision`` goes up, so an analysis running now on the old calibration
    does not close its window (``store.analysis.finish_window`` puts it back
    to pending); finished windows become pending and ready now.
    """
    affected = (AnalysisWindow.device_id == device_id) & (AnalysisWindow.end_at > since)
    n = session.execute(
        update(AnalysisWindow)
        .where(affected, AnalysisWindow.status.in_(("done", "skipped", "failed")))
        .values(status="pending", ready_at=now, revision=AnalysisWindow.revision + 1)
    ).rowcount
    n += session.execute(
        update(AnalysisWindow).where(affected, AnalysisWindow.status == "running")
        .values(revision=AnalysisWindow.revision + 1)
    ).rowcount
    return n


def subscriptions(session: Session, patient_ids: list[int] | None, created_by: str | None = None):
    from carewatch.store.alert_models import WebhookSubscription

    q = select(WebhookSubscription).order_by(WebhookSubscription.id)
    if patient_ids is not None:
        q = q.where(WebhookSubscription.patient_id.in_(patient_ids))
    if created_by is not None:
        q = q.where(WebhookSubscription.created_by == created_by)
    return list(session.scalars(q))


def get_subscription(session: Session, subscription_id: int):
    from carewatch.store.alert_models import WebhookSubscription

    return session.get(WebhookSubscription, subscription_id)


def delete_subscription(session: Session, subscription_id: int) -> bool:
    """Delete a subscription with its deliveries and attempts (foreign keys cascade)."""
    from sqlalchemy import delete

    from carewatch.store.alert_models import WebhookAttempt, WebhookDelivery, WebhookSubscription

    deliveries = select(WebhookDelivery.id).where(WebhookDelivery.subscription_id == subscription_id)
    session.execute(delete(WebhookAttempt).where(WebhookAttempt.delivery_id.in_(deliveries)))
    session.execute(delete(WebhookDelivery).where(WebhookDelivery.subscription_id == subscription_id))
    return session.execute(delete(WebhookSubscription).where(WebhookSubscription.id == subscription_id)).rowcount > 0


def recent_deliveries(session: Session, subscription_id: int, limit: int):
    """The subscription's newest deliveries with their attempts: ``[(delivery, [attempt, …]), …]``."""
    from carewatch.store.alert_models import WebhookAttempt, WebhookDelivery

    rows = list(session.scalars(select(WebhookDelivery).where(WebhookDelivery.subscription_id == subscription_id)
                                .order_by(WebhookDelivery.id.desc()).limit(limit)))
    attempts: dict[int, list] = {d.id: [] for d in rows}
    if rows:
        for a in session.scalars(select(WebhookAttempt).where(WebhookAttempt.delivery_id.in_(list(attempts)))
                                 .order_by(WebhookAttempt.delivery_id, WebhookAttempt.attempt)):
            attempts[a.delivery_id].append(a)
    return [(d, attempts[d.id]) for d in rows]
