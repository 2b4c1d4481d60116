"""Every query of the calibration domain.  Functions take an open session and never commit."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from carewatch.calibration.enums import SessionStatus
from carewatch.calibration.models import Calibration, CalibrationSession
from carewatch.devices.models import Device
from carewatch.signal.types import DEFAULT_MOUNT
from carewatch.store.models import utcnow


def add_calibration(
    session: Session,
    device_id: int,
    document: dict[str, Any],
    *,
    effective_from: datetime,
    quality: dict[str, Any] | None = None,
    note: str | None = None,
) -> Calibration:
    """Store the next calibration version of a board (the Calibration JSON document)."""
    session.scalars(select(Device.id).where(Device.id == device_id).with_for_update()).one()
    version = (session.scalar(select(func.max(Calibration.version)).where(Calibration.device_id == device_id)) or 0) + 1
    cal = Calibration(
        device_id=device_id,
        version=version,
        effective_from=effective_from,
        document=document,
        quality=quality,
        note=note,
    )
    session.add(cal)
    session.flush()
    return cal


def calibration_at(session: Session, device_id: int, at: datetime) -> Calibration | None:
    """The calibration valid for frames recorded at ``at``: latest effective, then latest version."""
    return session.scalar(
        select(Calibration)
        .where(Calibration.device_id == device_id, Calibration.effective_from <= at)
        .order_by(Calibration.effective_from.desc(), Calibration.version.desc())
        .limit(1)
    )


def calibration_history(session: Session, device_id: int) -> list[Calibration]:
    return list(
        session.scalars(select(Calibration).where(Calibration.device_id == device_id).order_by(Calibration.version))
    )


def calibration_version(session: Session, device_id: int, version: int) -> Calibration | None:
    return session.scalar(select(Calibration).where(Calibration.device_id == device_id, Calibration.version == version))


def create_calibration_session(session: Session, device_id: int, created_by: str) -> CalibrationSession:
    row = CalibrationSession(device_id=device_id, created_by=created_by, captures={}, status=SessionStatus.OPEN)
    session.add(row)
    session.flush()
    return row


def get_calibration_session(
    session: Session, device_id: int, session_id: int, *, lock: bool = False
) -> CalibrationSession | None:
    q = select(CalibrationSession).where(CalibrationSession.id == session_id, CalibrationSession.device_id == device_id)
    if lock:
        q = q.with_for_update()
    return session.scalar(q)


def save_calibration_session(
    session: Session,
    row: CalibrationSession,
    *,
    captures: dict | None = None,
    status: str | None = None,
    result: dict | None = None,
    calibration_id: int | None = None,
) -> None:
    if captures is not None:
        row.captures = dict(captures)  # a new object so the JSON column is written
    if status is not None:
        row.status = status
    if result is not None:
        row.result = result
    if calibration_id is not None:
        row.calibration_id = calibration_id
    row.updated_at = utcnow()
    session.flush()


def mounts_at(session: Session, device_ids: list[int], at: datetime) -> dict[int, str]:
    """Per board, the ``mount`` of its calibration in force at ``at`` (boards without one are left out)."""
    rows = session.execute(
        select(Calibration.device_id, Calibration.document)
        .where(Calibration.device_id.in_(device_ids), Calibration.effective_from <= at)
        .order_by(Calibration.device_id, Calibration.effective_from, Calibration.version)
    )
    return {device_id: str(document.get("mount", DEFAULT_MOUNT)) for device_id, document in rows}
