"""``/devices`` and ``/api-keys``: boards, their assignments, gaps, counters and ingest keys."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response

from carewatch.accounts.dependencies import AdminUser, StaffUser
from carewatch.api.deps import SessionDep, SettingsDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.devices import service
from carewatch.devices.schemas import (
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
from carewatch.timebounds import BoundedDatetime

router = APIRouter(tags=["devices"], responses=responses(401, 403))
DeviceId = Annotated[int, Path(ge=1, le=2**31 - 1)]


@router.get("/devices", response_model=list[DeviceOut], summary="Boards with counters and current assignment")
def list_devices(staff: StaffUser, session: SessionDep) -> list[DeviceOut]:
    return service.list_devices(session)


@router.post(
    "/devices",
    response_model=DeviceOut,
    status_code=201,
    responses=responses(409, 422),
    summary="Register a board (admin)",
)
def register_device(body: DeviceCreate, admin: AdminUser, session: WriteSessionDep) -> DeviceOut:
    return service.register_device(session, new=body)


@router.get("/devices/{device_id}", response_model=DeviceOut, responses=responses(404), summary="One board")
def get_device(device_id: DeviceId, staff: StaffUser, session: SessionDep) -> DeviceOut:
    return service.describe_device(session, device_id=device_id)


@router.patch(
    "/devices/{device_id}",
    response_model=DeviceOut,
    responses=responses(404, 422),
    summary="Change the sensor separation (admin)",
)
def update_device(device_id: DeviceId, body: DeviceUpdate, admin: AdminUser, session: WriteSessionDep) -> DeviceOut:
    return service.update_device(session, device_id=device_id, changes=body)


@router.get(
    "/devices/{device_id}/assignments",
    response_model=list[AssignmentOut],
    responses=responses(404),
    summary="Who wore the board when",
)
def list_assignments(device_id: DeviceId, staff: StaffUser, session: SessionDep) -> list[AssignmentOut]:
    return service.list_assignments(session, device_id=device_id)


@router.post(
    "/devices/{device_id}/assignments",
    response_model=AssignmentOut,
    status_code=201,
    responses=responses(404, 409, 422),
    summary="Give the board to a patient from a time on (admin)",
)
def assign(
    device_id: DeviceId, body: AssignmentCreate, admin: AdminUser, session: WriteSessionDep, request: Request
) -> AssignmentOut:
    return service.assign_device(
        session,
        device_id=device_id,
        patient_id=body.patient_id,
        start_at=body.start_at,
        webhooks=request.app.state.webhook_settings,
    )


@router.post(
    "/devices/{device_id}/unassign",
    status_code=204,
    responses=responses(404, 409),
    summary="End the board's current assignment (admin)",
)
def unassign(
    device_id: DeviceId, body: Unassign, admin: AdminUser, session: WriteSessionDep, request: Request
) -> Response:
    service.unassign_device(session, device_id=device_id, at=body.at, webhooks=request.app.state.webhook_settings)
    return Response(status_code=204)


@router.get(
    "/devices/{device_id}/recording",
    response_class=Response,
    responses={
        **responses(404, 422),
        200: {"content": {"application/zip": {}}, "description": "CSV files and their calibrations"},
    },
    summary="The board's raw recording over a time range, as carewatch analyze reads it (admin)",
)
def recording(
    device_id: DeviceId,
    admin: AdminUser,
    session: SessionDep,
    start: Annotated[BoundedDatetime, Query(alias="from")],
    end: Annotated[BoundedDatetime, Query(alias="to")],
) -> Response:
    data = service.export_recording(session, device_id=device_id, start=start, end=end)
    name = f"recording-{device_id}-{start:%Y%m%dT%H%M%S}.zip"
    return Response(
        data, media_type="application/zip", headers={"content-disposition": f'attachment; filename="{name}"'}
    )


@router.get(
    "/devices/{device_id}/gaps",
    response_model=list[GapOut],
    responses=responses(404, 422),
    summary="Frames that never arrived",
)
def gaps(
    device_id: DeviceId,
    staff: StaffUser,
    session: SessionDep,
    start: Annotated[BoundedDatetime | None, Query()] = None,
    end: Annotated[BoundedDatetime | None, Query()] = None,
    limit: int = Query(default=1000, ge=1, le=10000),
) -> list[GapOut]:
    return service.list_gaps(session, device_id=device_id, start=start, end=end, limit=limit)


@router.get(
    "/devices/{device_id}/api-keys",
    response_model=list[KeyOut],
    responses=responses(404),
    summary="The board's ingest keys (admin)",
)
def device_keys(device_id: DeviceId, admin: AdminUser, session: SessionDep) -> list[KeyOut]:
    return service.device_keys(session, device_id=device_id)


@router.post(
    "/devices/{device_id}/api-keys",
    response_model=KeyCreated,
    status_code=201,
    responses=responses(404),
    summary="A new ingest key for the board (secret shown once; admin)",
)
def new_device_key(
    device_id: DeviceId, body: KeyCreate, admin: AdminUser, session: WriteSessionDep, settings: SettingsDep
) -> KeyCreated:
    return service.new_key(session, pepper=settings.pepper, label=body.label, device_id=device_id)


@router.get("/api-keys", response_model=list[KeyOut], summary="Gateway keys (any registered board; admin)")
def gateway_keys(admin: AdminUser, session: SessionDep) -> list[KeyOut]:
    return service.gateway_keys(session)


@router.post("/api-keys", response_model=KeyCreated, status_code=201, summary="A new gateway key (admin)")
def new_gateway_key(body: KeyCreate, admin: AdminUser, session: WriteSessionDep, settings: SettingsDep) -> KeyCreated:
    return service.new_key(session, pepper=settings.pepper, label=body.label)


@router.delete("/api-keys/{key_id}", status_code=204, responses=responses(404), summary="Revoke a key (admin)")
def revoke_key(key_id: Annotated[str, Path(max_length=32)], admin: AdminUser, session: WriteSessionDep) -> Response:
    service.revoke_key(session, key_id=key_id)
    return Response(status_code=204)
