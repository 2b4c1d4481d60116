"""``/devices`` and ``/api-keys``: boards, their assignments, gaps, counters and ingest keys."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response

from carewatch.api.auth.dependencies import AdminUser, StaffUser
from carewatch.api.deps import SessionDep, SettingsDep, WriteSessionDep
from carewatch.api.devices.schemas import (
    AssignmentCreate,
    AssignmentOut,
    DeviceCreate,
    DeviceOut,
    DeviceUpdate,
    GapOut,
    KeyCreate,
    KeyCreated,
    KeyOut,
    Unassign,
)
from carewatch.api.devices.service import changed_hands
from carewatch.api.problems import responses
from carewatch.store import queries, registry
from carewatch.store.models import Device, utcnow
from carewatch.timebounds import BoundedDatetime

router = APIRouter(tags=["devices"], responses=responses(401, 403))
DeviceId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _out(session, device: Device, assignment=None) -> DeviceOut:
    gaps, missing = registry.gap_totals(session, device.id)
    return DeviceOut(
        id=device.id, serial_number=device.serial_number, radio_id=device.radio_id, n_sensors=device.n_sensors,
        separation_m=device.separation_m, sampling_hz=device.sampling_hz, created_at=device.created_at,
        last_frame_at=device.last_frame_at, frames_stored=device.frames_stored,
        frames_duplicate=device.frames_duplicate, frames_rejected=device.frames_rejected,
        crc_errors=device.crc_errors, gaps=gaps, frames_missing=missing,
        assignment=None if assignment is None else AssignmentOut.model_validate(assignment))


def _device(session, device_id: int) -> Device:
    device = registry.get_device(session, device_id)
    if device is None:
        raise HTTPException(404, "no such device")
    return device


@router.get("/devices", response_model=list[DeviceOut], summary="Boards with counters and current assignment")
def list_devices(staff: StaffUser, session: SessionDep) -> list[DeviceOut]:
    devices = registry.list_devices(session)
    current = registry.current_assignments(session, [d.id for d in devices])
    return [_out(session, d, current.get(d.id)) for d in devices]


@router.post("/devices", response_model=DeviceOut, status_code=201, responses=responses(409, 422),
             summary="Register a board (admin)")
def register_device(body: DeviceCreate, admin: AdminUser, session: WriteSessionDep) -> DeviceOut:
    if registry.device_by_serial_or_radio(session, body.serial_number, body.radio_id) is not None:
        raise HTTPException(409, "a board with this serial number or radio id exists")
    if body.n_sensors == 1 and body.separation_m is not None:
        raise HTTPException(422, "a one-sensor board has no separation")
    device = queries.register_device(session, serial_number=body.serial_number, radio_id=body.radio_id,
                                     n_sensors=body.n_sensors, separation_m=body.separation_m,
                                     sampling_hz=body.sampling_hz)
    session.commit()
    return _out(session, device)


@router.get("/devices/{device_id}", response_model=DeviceOut, responses=responses(404), summary="One board")
def get_device(device_id: DeviceId, staff: StaffUser, session: SessionDep) -> DeviceOut:
    device = _device(session, device_id)
    return _out(session, device, registry.current_assignments(session, [device.id]).get(device.id))


@router.patch("/devices/{device_id}", response_model=DeviceOut, responses=responses(404, 422),
              summary="Change the sensor separation (admin)")
def update_device(device_id: DeviceId, body: DeviceUpdate, admin: AdminUser, session: WriteSessionDep) -> DeviceOut:
    device = _device(session, device_id)
    if body.separation_m is not None and device.n_sensors == 1:
        raise HTTPException(422, "a one-sensor board has no separation")
    device.separation_m = body.separation_m
    session.commit()
    return _out(session, device, registry.current_assignments(session, [device.id]).get(device.id))


@router.get("/devices/{device_id}/assignments", response_model=list[AssignmentOut], responses=responses(404),
            summary="Who wore the board when")
def list_assignments(device_id: DeviceId, staff: StaffUser, session: SessionDep) -> list[AssignmentOut]:
    _device(session, device_id)
    return [AssignmentOut.model_validate(a) for a in registry.assignments_of_device(session, device_id)]


@router.post("/devices/{device_id}/assignments", response_model=AssignmentOut, status_code=201,
             responses=responses(404, 409, 422), summary="Give the board to a patient from a time on (admin)")
def assign(device_id: DeviceId, body: AssignmentCreate, admin: AdminUser, session: WriteSessionDep,
           request: Request) -> AssignmentOut:
    _device(session, device_id)
    patient = registry.get_patient(session, body.patient_id)
    if patient is None or patient.archived_at is not None:
        raise HTTPException(404, "no such patient")
    start = body.start_at or utcnow()
    latest = registry.latest_assignment_start(session, device_id)
    if latest is not None and start <= latest:
        raise HTTPException(409, f"the board's latest assignment starts {latest.isoformat()}; start after it")
    assignment = queries.assign_device(session, device_id, patient.id, start)
    changed_hands(session, device_id, start, request.app.state.webhook_settings)
    session.commit()
    return AssignmentOut.model_validate(assignment)


@router.post("/devices/{device_id}/unassign", status_code=204, responses=responses(404, 409),
             summary="End the board's current assignment (admin)")
def unassign(device_id: DeviceId, body: Unassign, admin: AdminUser, session: WriteSessionDep,
             request: Request) -> Response:
    _device(session, device_id)
    end = body.at or utcnow()
    if registry.end_assignment(session, device_id, end) == 0:
        raise HTTPException(409, "the board has no open assignment starting before that time")
    changed_hands(session, device_id, end, request.app.state.webhook_settings)
    session.commit()
    return Response(status_code=204)


@router.get("/devices/{device_id}/gaps", response_model=list[GapOut], responses=responses(404, 422),
            summary="Frames that never arrived")
def gaps(device_id: DeviceId, staff: StaffUser, session: SessionDep,
         start: Annotated[BoundedDatetime | None, Query()] = None, end: Annotated[BoundedDatetime | None, Query()] = None,
         limit: int = Query(default=1000, ge=1, le=10000)) -> list[GapOut]:
    _device(session, device_id)
    if start is not None and end is not None and start >= end:
        raise HTTPException(422, "start must be before end")
    return [GapOut.model_validate(g) for g in queries.list_gaps(session, device_id, start, end)[:limit]]


@router.get("/devices/{device_id}/api-keys", response_model=list[KeyOut], responses=responses(404),
            summary="The board's ingest keys (admin)")
def device_keys(device_id: DeviceId, admin: AdminUser, session: SessionDep) -> list[KeyOut]:
    _device(session, device_id)
    return [KeyOut.model_validate(k) for k in registry.api_keys(session, device_id)]


@router.post("/devices/{device_id}/api-keys", response_model=KeyCreated, status_code=201, responses=responses(404),
             summary="A new ingest key for the board (secret shown once; admin)")
def new_device_key(device_id: DeviceId, body: KeyCreate, admin: AdminUser, session: WriteSessionDep,
                   settings: SettingsDep) -> KeyCreated:
    _device(session, device_id)
    key, secret = queries.create_api_key(session, settings.pepper, device_id=device_id, label=body.label)
    session.commit()
    return KeyCreated(**KeyOut.model_validate(key).model_dump(), secret=secret)


@router.get("/api-keys", response_model=list[KeyOut], summary="Gateway keys (any registered board; admin)")
def gateway_keys(admin: AdminUser, session: SessionDep) -> list[KeyOut]:
    return [KeyOut.model_validate(k) for k in registry.api_keys(session, gateway=True)]


@router.post("/api-keys", response_model=KeyCreated, status_code=201, summary="A new gateway key (admin)")
def new_gateway_key(body: KeyCreate, admin: AdminUser, session: WriteSessionDep, settings: SettingsDep
                    ) -> KeyCreated:
    key, secret = queries.create_api_key(session, settings.pepper, label=body.label)
    session.commit()
    return KeyCreated(**KeyOut.model_validate(key).model_dump(), secret=secret)


@router.delete("/api-keys/{key_id}", status_code=204, responses=responses(404), summary="Revoke a key (admin)")
def revoke_key(key_id: Annotated[str, Path(max_length=32)], admin: AdminUser, session: WriteSessionDep) -> Response:
    if not queries.revoke_api_key(session, key_id):
        raise HTTPException(404, "no such live key")
    session.commit()
    return Response(status_code=204)
