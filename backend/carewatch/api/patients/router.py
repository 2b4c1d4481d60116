"""``/patients``: the overview with live status, patient records, relatives and settings."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Response

from carewatch.api.auth.dependencies import AdminUser, CurrentUser, StaffUser, VisiblePatient
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.patients import service
from carewatch.api.patients.schemas import (
    PatientCreate,
    PatientOut,
    PatientSettings,
    PatientSettingsUpdate,
    PatientUpdate,
    RelativeLink,
    RelativeOut,
)
from carewatch.api.problems import responses
from carewatch.behaviour.rules import Thresholds
from carewatch.store import accounts, analysis, queries, registry
from carewatch.store import alerts as alert_store
from carewatch.store.models import utcnow

router = APIRouter(prefix="/patients", tags=["patients"], responses=responses(401))
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]
PatientId = RowId
UserId = RowId


@router.get("", response_model=list[PatientOut], summary="Patients with live status")
def list_patients(user: CurrentUser, session: SessionDep,
                  include_archived: bool = Query(default=False)) -> list[PatientOut]:
    if user.is_staff:
        patients = registry.list_patients(session, include_archived=include_archived)
    else:
        patients = registry.list_patients_of_relative(session, user.id, include_archived)
    return service.with_status(session, patients, staff=user.is_staff)


@router.post("", response_model=PatientOut, status_code=201, responses=responses(403, 422),
             summary="Add a patient (admin)")
def create_patient(body: PatientCreate, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    patient = queries.create_patient(session, body.display_name, timezone=body.timezone)
    accounts.set_profile(session, patient.id, room=body.room, notes=body.notes)
    session.commit()
    return service.with_status(session, [patient], staff=True)[0]


@router.get("/{patient_id}", response_model=PatientOut, responses=responses(404), summary="One patient")
def get_patient(patient: VisiblePatient, user: CurrentUser, session: SessionDep) -> PatientOut:
    return service.with_status(session, [patient], staff=user.is_staff)[0]


def _editable(session, patient_id: int):
    patient = registry.get_patient(session, patient_id)
    if patient is None:
        raise HTTPException(404, "no such patient")
    return patient


@router.patch("/{patient_id}", response_model=PatientOut, responses=responses(403, 404, 422),
              summary="Change name, time zone, room, notes (admin)")
def update_patient(patient_id: PatientId, body: PatientUpdate, admin: AdminUser, session: WriteSessionDep
                   ) -> PatientOut:
    patient = _editable(session, patient_id)
    if body.display_name is not None:
        patient.display_name = body.display_name
    if body.timezone is not None:
        patient.timezone = body.timezone
    accounts.set_profile(session, patient.id, room=body.room, notes=body.notes)
    session.commit()
    return service.with_status(session, [patient], staff=True)[0]


@router.post("/{patient_id}/archive", response_model=PatientOut, responses=responses(403, 404),
             summary="Archive a patient (admin); results are kept")
def archive_patient(patient_id: PatientId, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    patient = _editable(session, patient_id)
    patient.archived_at = patient.archived_at or utcnow()
    session.commit()
    return service.with_status(session, [patient], staff=True)[0]


@router.post("/{patient_id}/unarchive", response_model=PatientOut, responses=responses(403, 404),
             summary="Bring an archived patient back (admin)")
def unarchive_patient(patient_id: PatientId, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    patient = _editable(session, patient_id)
    patient.archived_at = None
    session.commit()
    return service.with_status(session, [patient], staff=True)[0]


def _settings(session, patient) -> PatientSettings:
    overrides = analysis.thresholds_of(session, patient.id)
    return PatientSettings(timezone=patient.timezone, overrides=overrides,
                           thresholds=Thresholds.effective(overrides).as_dict())


@router.get("/{patient_id}/settings", response_model=PatientSettings, responses=responses(404),
            summary="Time zone and rule thresholds (night hours, …)")
def get_settings(patient: VisiblePatient, session: SessionDep) -> PatientSettings:
    return _settings(session, patient)


@router.put("/{patient_id}/settings", response_model=PatientSettings, responses=responses(403, 404, 422),
            summary="Set time zone and threshold overrides (admin)")
def put_settings(patient_id: PatientId, body: PatientSettingsUpdate, admin: AdminUser, session: WriteSessionDep
                 ) -> PatientSettings:
    patient = _editable(session, patient_id)
    if body.timezone is not None:
        patient.timezone = body.timezone
    if body.overrides is not None:
        analysis.set_thresholds(session, patient.id, Thresholds.validate_overrides(body.overrides))  # InputError → 422
    session.commit()
    return _settings(session, patient)


@router.get("/{patient_id}/relatives", response_model=list[RelativeOut], responses=responses(403, 404),
            summary="Relatives linked to the patient (staff)")
def list_relatives(patient_id: PatientId, staff: StaffUser, session: SessionDep) -> list[RelativeOut]:
    _editable(session, patient_id)
    return [RelativeOut(user_id=u.id, username=u.username, display_name=u.display_name, relation=r.relation)
            for r, u in accounts.relatives_of(session, patient_id)]


@router.put("/{patient_id}/relatives/{user_id}", response_model=RelativeOut, responses=responses(403, 404, 422),
            summary="Link a relative to the patient (admin)")
def link_relative(patient_id: PatientId, user_id: UserId, body: RelativeLink, admin: AdminUser,
                  session: WriteSessionDep) -> RelativeOut:
    _editable(session, patient_id)
    user = accounts.get_user(session, user_id)
    if user is None:
        raise HTTPException(404, "no such user")
    if user.role != "relative":
        raise HTTPException(422, "only users with the relative role can be linked")
    link = accounts.link_relative(session, patient_id, user_id, body.relation)
    session.commit()
    return RelativeOut(user_id=user.id, username=user.username, display_name=user.display_name,
                       relation=link.relation)


@router.delete("/{patient_id}/relatives/{user_id}", status_code=204, responses=responses(403, 404),
               summary="Unlink a relative (admin)")
def unlink_relative(patient_id: PatientId, user_id: UserId, admin: AdminUser, session: WriteSessionDep) -> Response:
    user = accounts.get_user(session, user_id)
    if user is None or not accounts.unlink_relative(session, patient_id, user_id):
        raise HTTPException(404, "no such link")
    alert_store.revoke_subscriptions(session, user.username, "unlinked from the patient", patient_id=patient_id)
    session.commit()
    return Response(status_code=204)
