"""``/patients``: the overview with live status, patient records, relatives and settings."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Response

from carewatch.accounts.dependencies import AdminUser, CurrentUser, StaffUser, VisiblePatient
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.patients import service
from carewatch.patients.schemas import (
    PatientCreate,
    PatientOut,
    PatientSettings,
    PatientSettingsUpdate,
    PatientUpdate,
    RelativeLink,
    RelativeOut,
)

router = APIRouter(prefix="/patients", tags=["patients"], responses=responses(401))
RowId = Annotated[int, Path(ge=1, le=2**31 - 1)]
PatientId = RowId
UserId = RowId


@router.get("", response_model=list[PatientOut], summary="Patients with live status")
def list_patients(
    user: CurrentUser, session: SessionDep, include_archived: bool = Query(default=False)
) -> list[PatientOut]:
    return service.list_patients(session, viewer_id=user.id, staff=user.is_staff, include_archived=include_archived)


@router.post(
    "", response_model=PatientOut, status_code=201, responses=responses(403, 422), summary="Add a patient (admin)"
)
def create_patient(body: PatientCreate, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    return service.create_patient(session, new=body)


@router.get("/{patient_id}", response_model=PatientOut, responses=responses(404), summary="One patient")
def get_patient(patient: VisiblePatient, user: CurrentUser, session: SessionDep) -> PatientOut:
    return service.describe_patient(session, patient=patient, staff=user.is_staff)


@router.patch(
    "/{patient_id}",
    response_model=PatientOut,
    responses=responses(403, 404, 422),
    summary="Change name, time zone, room, notes (admin)",
)
def update_patient(
    patient_id: PatientId, body: PatientUpdate, admin: AdminUser, session: WriteSessionDep
) -> PatientOut:
    return service.update_patient(session, patient_id=patient_id, changes=body)


@router.post(
    "/{patient_id}/archive",
    response_model=PatientOut,
    responses=responses(403, 404),
    summary="Archive a patient (admin); results are kept",
)
def archive_patient(patient_id: PatientId, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    return service.archive_patient(session, patient_id=patient_id)


@router.post(
    "/{patient_id}/unarchive",
    response_model=PatientOut,
    responses=responses(403, 404),
    summary="Bring an archived patient back (admin)",
)
def unarchive_patient(patient_id: PatientId, admin: AdminUser, session: WriteSessionDep) -> PatientOut:
    return service.unarchive_patient(session, patient_id=patient_id)


@router.get(
    "/{patient_id}/settings",
    response_model=PatientSettings,
    responses=responses(404),
    summary="Time zone and rule thresholds (night hours, …)",
)
def get_settings(patient: VisiblePatient, session: SessionDep) -> PatientSettings:
    return service.patient_settings(session, patient=patient)


@router.put(
    "/{patient_id}/settings",
    response_model=PatientSettings,
    responses=responses(403, 404, 422),
    summary="Set time zone and threshold overrides (admin)",
)
def put_settings(
    patient_id: PatientId, body: PatientSettingsUpdate, admin: AdminUser, session: WriteSessionDep
) -> PatientSettings:
    return service.set_patient_settings(session, patient_id=patient_id, changes=body)


@router.get(
    "/{patient_id}/relatives",
    response_model=list[RelativeOut],
    responses=responses(403, 404),
    summary="Relatives linked to the patient (staff)",
)
def list_relatives(patient_id: PatientId, staff: StaffUser, session: SessionDep) -> list[RelativeOut]:
    return service.list_relatives(session, patient_id=patient_id)


@router.put(
    "/{patient_id}/relatives/{user_id}",
    response_model=RelativeOut,
    responses=responses(403, 404, 422),
    summary="Link a relative to the patient (admin)",
)
def link_relative(
    patient_id: PatientId, user_id: UserId, body: RelativeLink, admin: AdminUser, session: WriteSessionDep
) -> RelativeOut:
    return service.link_relative(session, patient_id=patient_id, user_id=user_id, relation=body.relation)


@router.delete(
    "/{patient_id}/relatives/{user_id}",
    status_code=204,
    responses=responses(403, 404),
    summary="Unlink a relative (admin)",
)
def unlink_relative(patient_id: PatientId, user_id: UserId, admin: AdminUser, session: WriteSessionDep) -> Response:
    service.unlink_relative(session, patient_id=patient_id, user_id=user_id)
    return Response(status_code=204)
