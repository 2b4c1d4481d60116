"""``/alerts``: list/filter, acknowledge, resolve, snooze, notes, audit trail; ``/patients/{id}/snoozes``."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query

from carewatch.api.alerts import visibility
from carewatch.api.alerts.schemas import (
    AlertOut,
    AuditOut,
    Kind,
    Note,
    NoteText,
    PatientSnoozeIn,
    Severity,
    SnoozeIn,
    SnoozeOut,
    Status,
)
from carewatch.api.auth.dependencies import CurrentUser, Principal, StaffUser, VisiblePatient, visible_patient
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.errors import InputError
from carewatch.store import accounts, results
from carewatch.store import alerts as store
from carewatch.store.models import utcnow
from carewatch.timebounds import BoundedDatetimeText

router = APIRouter(tags=["alerts"], responses=responses(401))
AlertId = Annotated[int, Path(ge=1, le=2**62)]


def _visible_alert(session, user: Principal, alert_id: int):
    alert = results.get_alert(session, alert_id)
    if alert is None:
        raise HTTPException(404, "no such alert")
    if not user.is_staff and (alert.audience != "relatives"
                              or not accounts.is_linked(session, alert.patient_id, user.id)):
        raise HTTPException(404, "no such alert")
    return alert


@router.get("/alerts", response_model=list[AlertOut], responses=responses(404, 422),
            summary="Alerts, newest first; relatives see their patients' alerts only")
def list_alerts(user: CurrentUser, session: SessionDep,
                patient_id: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
                status: Status | None = None, kind: Kind | None = None, severity: Severity | None = None,
                since: Annotated[BoundedDatetimeText | None, Query(description="ISO time; alerts ending after it")] = None,
                limit: Annotated[int, Query(ge=1, le=1000)] = 200,
                before_id: Annotated[int | None, Query(ge=1, le=2**62, description="Page: ids below this")] = None
                ) -> list[AlertOut]:
    from datetime import datetime

    since_at = None
    if since is not None:
        try:
            since_at = datetime.fromisoformat(since.replace("Z", "+00:00"))
        except ValueError:
            raise HTTPException(422, "since is not an ISO 8601 time") from None
        if since_at.tzinfo is None:
            raise HTTPException(422, "since needs a UTC offset")
    if patient_id is not None:
        ids = [visible_patient(session, user, patient_id).id]
    else:
        ids = None if user.is_staff else sorted(accounts.patients_of_relative(session, user.id))
    rows = results.alerts_page(session, ids, status=status, kind=kind, severity=severity,
                               audience=None if user.is_staff else "relatives", since=since_at, until=None,
                               limit=limit, before_id=before_id)
    return [_seen_by(user, AlertOut.model_validate(a)) for a in rows]


def _seen_by(user: Principal, alert: AlertOut) -> AlertOut:
    return alert if user.is_staff else visibility.alert_for_relative(alert)


@router.get("/alerts/{alert_id}", response_model=AlertOut, responses=responses(404), summary="One alert")
def get_alert(alert_id: AlertId, user: CurrentUser, session: SessionDep) -> AlertOut:
    return _seen_by(user, AlertOut.model_validate(_visible_alert(session, user, alert_id)))


@router.get("/alerts/{alert_id}/audit", response_model=list[AuditOut], responses=responses(404),
            summary="Every change of the alert (a relative: what happened, without staff names and notes)")
def audit(alert_id: AlertId, user: CurrentUser, session: SessionDep) -> list[AuditOut]:
    _visible_alert(session, user, alert_id)
    trail = [AuditOut.model_validate(a) for a in store.audit_trail(session, alert_id)]
    return trail if user.is_staff else visibility.trail_for_relative(trail)


def _transition(fn, session, user: Principal, alert_id: int, note: str | None) -> AlertOut:
    _visible_alert(session, user, alert_id)
    try:
        alert = fn(session, alert_id, user.username, note)
    except InputError as exc:
        raise HTTPException(409, exc.detail) from None
    session.commit()
    return AlertOut.model_validate(alert)


@router.post("/alerts/{alert_id}/acknowledge", response_model=AlertOut, responses=responses(403, 404, 409),
             summary="open → acknowledged (staff)")
def acknowledge(alert_id: AlertId, body: Note, staff: StaffUser, session: WriteSessionDep) -> AlertOut:
    return _transition(store.acknowledge, session, staff, alert_id, body.note)


@router.post("/alerts/{alert_id}/resolve", response_model=AlertOut, responses=responses(403, 404, 409),
             summary="open or acknowledged → resolved (staff)")
def resolve(alert_id: AlertId, body: Note, staff: StaffUser, session: WriteSessionDep) -> AlertOut:
    return _transition(store.resolve, session, staff, alert_id, body.note)


@router.post("/alerts/{alert_id}/notes", response_model=AuditOut, status_code=201, responses=responses(403, 404),
             summary="Add a note to the alert's trail (staff)")
def add_note(alert_id: AlertId, body: NoteText, staff: StaffUser, session: WriteSessionDep) -> AuditOut:
    _visible_alert(session, staff, alert_id)
    store.audit(session, alert_id, staff.username, "note", text=body.text, visibility=body.visibility)
    session.commit()
    return AuditOut.model_validate(store.audit_trail(session, alert_id)[-1])


def _until(body: SnoozeIn):
    until = body.until or utcnow() + timedelta(minutes=body.minutes)
    if until <= utcnow():
        raise HTTPException(422, "until is in the past")
    return until


@router.post("/alerts/{alert_id}/snooze", response_model=SnoozeOut, status_code=201,
             responses=responses(403, 404, 422), summary="No notifications of this alert's kind for the patient for a while (staff)")
def snooze_alert(alert_id: AlertId, body: SnoozeIn, staff: StaffUser, session: WriteSessionDep) -> SnoozeOut:
    alert = _visible_alert(session, staff, alert_id)
    s = store.snooze(session, alert.patient_id, alert.kind, _until(body), staff.username, body.note)
    session.commit()
    return SnoozeOut.model_validate(s)


@router.get("/patients/{patient_id}/snoozes", response_model=list[SnoozeOut], responses=responses(404),
            summary="Snoozes in force for the patient")
def list_snoozes(patient: VisiblePatient, session: SessionDep) -> list[SnoozeOut]:
    return [SnoozeOut.model_validate(s) for s in results.snoozes_of(session, patient.id, utcnow())]


@router.post("/patients/{patient_id}/snoozes", response_model=SnoozeOut, status_code=201,
             responses=responses(403, 404, 422), summary="Snooze one kind of alert for the patient (staff)")
def snooze_kind(patient: VisiblePatient, body: PatientSnoozeIn, staff: StaffUser, session: WriteSessionDep
                ) -> SnoozeOut:
    s = store.snooze(session, patient.id, body.kind, _until(body), staff.username, body.note)
    session.commit()
    return SnoozeOut.model_validate(s)
