"""Every query of the patients domain.  Functions take an open session and never commit."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, cast

from sqlalchemy import CursorResult, delete, select
from sqlalchemy.orm import Session

from carewatch.accounts.models import User
from carewatch.patients.models import Patient, PatientProfile, PatientRelative


def create_patient(session: Session, display_name: str, *, timezone: str = "UTC") -> Patient:
    patient = Patient(display_name=display_name, timezone=timezone)
    session.add(patient)
    session.flush()
    return patient


def list_patients(session: Session, *, ids: set[int] | None = None, include_archived: bool = False) -> list[Patient]:
    q = select(Patient).order_by(Patient.id)
    if ids is not None:
        q = q.where(Patient.id.in_(sorted(ids)))
    if not include_archived:
        q = q.where(Patient.archived_at.is_(None))
    return list(session.scalars(q))


def list_patients_of_relative(session: Session, user_id: int, include_archived: bool = False) -> list[Patient]:
    q = (
        select(Patient)
        .join(PatientRelative, PatientRelative.patient_id == Patient.id)
        .where(PatientRelative.user_id == user_id)
        .order_by(Patient.id)
    )
    if not include_archived:
        q = q.where(Patient.archived_at.is_(None))
    return list(session.scalars(q))


def patient_by_name(session: Session, display_name: str) -> Patient | None:
    return session.scalars(select(Patient).where(Patient.display_name == display_name).order_by(Patient.id)).first()


def get_patient(session: Session, patient_id: int) -> Patient | None:
    return session.get(Patient, patient_id)


def link_relative(session: Session, patient_id: int, user_id: int, relation: str = "") -> PatientRelative:
    row = session.get(PatientRelative, (patient_id, user_id))
    if row is None:
        row = PatientRelative(patient_id=patient_id, user_id=user_id, relation=relation)
        session.add(row)
    else:
        row.relation = relation
    session.flush()
    return row


def unlink_relative(session: Session, patient_id: int, user_id: int) -> bool:
    result = session.execute(
        delete(PatientRelative).where(PatientRelative.patient_id == patient_id, PatientRelative.user_id == user_id)
    )
    return cast(CursorResult[Any], result).rowcount > 0


def relatives_of(session: Session, patient_id: int) -> list[tuple[PatientRelative, User]]:
    return [
        (r, u)
        for r, u in session.execute(
            select(PatientRelative, User)
            .join(User, User.id == PatientRelative.user_id)
            .where(PatientRelative.patient_id == patient_id)
            .order_by(User.id)
        )
    ]


def patients_of_relative(session: Session, user_id: int) -> set[int]:
    return set(session.scalars(select(PatientRelative.patient_id).where(PatientRelative.user_id == user_id)))


def is_linked(session: Session, patient_id: int, user_id: int) -> bool:
    return session.get(PatientRelative, (patient_id, user_id)) is not None


def profiles(session: Session, patient_ids: Iterable[int]) -> dict[int, PatientProfile]:
    ids = list(patient_ids)
    if not ids:
        return {}
    return {p.patient_id: p for p in session.scalars(select(PatientProfile).where(PatientProfile.patient_id.in_(ids)))}


def set_profile(
    session: Session, patient_id: int, *, room: str | None = None, notes: str | None = None
) -> PatientProfile:
    row = session.get(PatientProfile, patient_id)
    if row is None:
        row = PatientProfile(patient_id=patient_id, room="", notes="")
        session.add(row)
    if room is not None:
        row.room = room
    if notes is not None:
        row.notes = notes
    session.flush()
    return row
