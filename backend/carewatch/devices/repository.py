"""Every query of the devices domain.  Functions take an open session and never commit."""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime
from typing import Any, cast

from sqlalchemy import CursorResult, func, select, update
from sqlalchemy.orm import Session

from carewatch.devices.models import Device, DeviceAssignment
from carewatch.signal.boards import BoardKind, board_spec


def register_device(
    session: Session,
    *,
    serial_number: str,
    radio_id: int,
    kind: BoardKind | None = None,
    n_sensors: int = 2,
    separation_m: float | None = None,
    sampling_hz: float = 162.0,
) -> Device:
    """A new board of ``kind`` (default: the pair, or the single board when ``n_sensors`` is 1)."""
    spec = board_spec(kind or (BoardKind.PAIR if n_sensors == 2 else BoardKind.SINGLE))
    device = Device(
        serial_number=serial_number,
        radio_id=radio_id,
        kind=spec.kind.value,
        n_sensors=spec.accelerometers,
        separation_m=separation_m,
        sampling_hz=sampling_hz,
    )
    session.add(device)
    session.flush()
    return device


def devices_by_radio_id(session: Session, radio_ids: Iterable[int]) -> dict[int, Any]:
    """``radio_id -> row(id, radio_id, kind, n_sensors, sampling_hz)`` of the registered boards among ``radio_ids``."""
    ids = sorted({int(r) for r in radio_ids})
    if not ids:
        return {}
    rows = session.execute(
        select(Device.id, Device.radio_id, Device.kind, Device.n_sensors, Device.sampling_hz).where(
            Device.radio_id.in_(ids)
        )
    )
    return {row.radio_id: row for row in rows}


def assign_device(session: Session, device_id: int, patient_id: int, start_at: datetime) -> DeviceAssignment:
    """Give the board to ``patient_id`` from ``start_at``, closing its open assignment."""
    session.execute(
        update(DeviceAssignment)
        .where(DeviceAssignment.device_id == device_id, DeviceAssignment.end_at.is_(None))
        .values(end_at=start_at)
    )
    assignment = DeviceAssignment(device_id=device_id, patient_id=patient_id, start_at=start_at)
    session.add(assignment)
    session.flush()
    return assignment


def patient_for_device_at(session: Session, device_id: int, at: datetime) -> int | None:
    """The patient who wore the board at ``at``, if any."""
    return session.scalar(
        select(DeviceAssignment.patient_id)
        .where(
            DeviceAssignment.device_id == device_id,
            DeviceAssignment.start_at <= at,
            (DeviceAssignment.end_at.is_(None)) | (DeviceAssignment.end_at > at),
        )
        .order_by(DeviceAssignment.start_at.desc())
        .limit(1)
    )


def assignments_of_patient(
    session: Session, patient_id: int, start_at: datetime, end_at: datetime
) -> list[DeviceAssignment]:
    """Assignments of the patient overlapping ``[start_at, end_at)``, oldest first."""
    return list(
        session.scalars(
            select(DeviceAssignment)
            .where(
                DeviceAssignment.patient_id == patient_id,
                DeviceAssignment.start_at < end_at,
                (DeviceAssignment.end_at.is_(None)) | (DeviceAssignment.end_at > start_at),
            )
            .order_by(DeviceAssignment.start_at)
        )
    )


def get_device(session: Session, device_id: int) -> Device | None:
    return session.get(Device, device_id)


def device_by_serial(session: Session, serial_number: str) -> Device | None:
    return session.scalar(select(Device).where(Device.serial_number == serial_number))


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
    return list(
        session.scalars(
            select(DeviceAssignment).where(DeviceAssignment.device_id == device_id).order_by(DeviceAssignment.start_at)
        )
    )


def end_assignment(session: Session, device_id: int, at: datetime) -> int:
    result = session.execute(
        update(DeviceAssignment)
        .where(
            DeviceAssignment.device_id == device_id, DeviceAssignment.end_at.is_(None), DeviceAssignment.start_at <= at
        )
        .values(end_at=at)
    )
    return cast(CursorResult[Any], result).rowcount


def latest_assignment_start(session: Session, device_id: int) -> datetime | None:
    return session.scalar(select(func.max(DeviceAssignment.start_at)).where(DeviceAssignment.device_id == device_id))
