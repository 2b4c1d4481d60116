"""``/devices/{id}/calibrations`` and ``/devices/{id}/calibration-sessions`` (admins only).

Still-recording offsets, the guided six-position procedure (start → capture
each position from recent frames or an upload → fit), separation from
turns, the live stillness indicator, history, activate / roll back.

Captures and the indicator use the frames that arrived: a frame lost on the
radio is a missing sample, and a span is judged when enough samples cover it
(``signal.calibrate.MIN_COVERAGE``, ``MAX_GAP_S``).  Otherwise, and when the
board has no recent frames, the answer is a 422 ``capture-refused`` problem
naming the reason (:class:`service.CaptureRefused`).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated

import numpy as np
from fastapi import APIRouter, File, Form, HTTPException, Path, UploadFile

from carewatch.api.auth.dependencies import AdminUser
from carewatch.api.calibration import service
from carewatch.api.calibration.schemas import (
    Apply,
    CalibrationOut,
    CaptureOut,
    FitIn,
    NewVersion,
    Orientation,
    RecentFrames,
    SeparationIn,
    SeparationOut,
    SessionOut,
    StillFromFrames,
    Stillness,
)
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.errors import InputError
from carewatch.signal.calibrate import ORIENTATIONS, StillCapture, estimate_separation, fit_offsets_from_still, fit_six_position
from carewatch.signal.calibration import counts_to_mps2
from carewatch.signal.types import Calibration
from carewatch.store import accounts, queries, registry
from carewatch.store.models import Device

router = APIRouter(prefix="/devices/{device_id}", tags=["calibration"], responses=responses(401, 403, 404, 422))
DeviceId = Annotated[int, Path(ge=1, le=2**31 - 1)]
SessionId = Annotated[int, Path(ge=1, le=2**31 - 1)]
Version = Annotated[int, Path(ge=1, le=2**31 - 1)]
INSTRUCTIONS = {o: f"Lay the board flat and still with its {o[1]} axis pointing {'up' if o[0] == '+' else 'down'}"
                for o in ORIENTATIONS}


def _device(session, device_id: int) -> Device:
    device = registry.get_device(session, device_id)
    if device is None:
        raise HTTPException(404, "no such device")
    return device


def _new_version(row, requeued: int) -> NewVersion:
    return NewVersion(calibration=CalibrationOut.model_validate(row), requeued_windows=requeued)


@router.get("/calibrations", response_model=list[CalibrationOut], summary="Calibration history, oldest first")
def history(device_id: DeviceId, admin: AdminUser, session: SessionDep) -> list[CalibrationOut]:
    _device(session, device_id)
    return [CalibrationOut.model_validate(c) for c in queries.calibration_history(session, device_id)]


@router.post("/calibrations/{version}/activate", response_model=NewVersion, status_code=201,
             summary="Make an earlier (or any) version current again: a new version with its document")
def activate(device_id: DeviceId, version: Version, body: Apply, admin: AdminUser, session: WriteSessionDep
             ) -> NewVersion:
    device = _device(session, device_id)
    old = registry.calibration_version(session, device_id, version)
    if old is None:
        raise HTTPException(404, "no such calibration version")
    cal = Calibration(**{k: v for k, v in old.document.items()
                         if k in ("zero_counts", "counts_per_mps2", "misalignment_rad", "separation_m", "sampling_hz",
                                  "mount")})
    mount = body.mount or old.document.get("mount")
    quality = {**(old.quality or {}), "activated_from_version": version, "by": admin.username}
    current, _ = service.current_calibration(session, device)
    if mount and mount != current.mount:
        quality["mount_changed_from"] = current.mount
    row, n = service.store_version(session, device, cal, quality=quality, effective_from=body.effective_from,
                                   note=body.note or f"activate v{version}", requeue=body.requeue, mount=mount)
    session.commit()
    return _new_version(row, n)


def _still_version(session, device, samples: service.Samples, up, body: Apply, admin) -> NewVersion:
    prior, prior_version = service.current_calibration(session, device)
    cap = service.capture(samples, device, prior)
    service.refuse_unless_judged(cap, samples)
    if not cap.still:
        raise service.CaptureRefused(cap.verdict, cap.reason, max_spread_mps2=round(cap.max_spread_mps2, 4),
                                     coverage=round(cap.coverage, 3))
    cal = fit_offsets_from_still(cap, up, prior)
    quality = {"method": "still", "up": up, "prior_version": prior_version,
               "capture": {**cap.to_json(), **samples.source}, "by": admin.username}
    row, n = service.store_version(session, device, cal, quality=quality, effective_from=body.effective_from,
                                   note=body.note, requeue=body.requeue, mount=body.mount)
    session.commit()
    return _new_version(row, n)


@router.post("/calibrations/still", response_model=NewVersion, status_code=201,
             summary="Offsets from the board's recent still frames with a known axis up (gains kept)")
def still_from_frames(device_id: DeviceId, body: StillFromFrames, admin: AdminUser, session: WriteSessionDep
                      ) -> NewVersion:
    device = _device(session, device_id)
    samples = service.recent_counts(session, device, body.seconds, body.end_at)
    return _still_version(session, device, samples, body.up, body, admin)


@router.post("/calibrations/still/upload", response_model=NewVersion, status_code=201,
             summary="Offsets from an uploaded still recording (CSV of raw counts)")
def still_from_upload(device_id: DeviceId, admin: AdminUser, session: WriteSessionDep,
                      file: Annotated[UploadFile, File()], up: Annotated[Orientation, Form()] = "+z",
                      requeue: Annotated[bool, Form()] = False) -> NewVersion:
    device = _device(session, device_id)
    samples = service.uploaded_counts(file.file.read(service.MAX_UPLOAD_BYTES + 1), file.filename or "", device)
    return _still_version(session, device, samples, up, Apply(requeue=requeue), admin)


@router.get("/stillness", response_model=Stillness, responses=responses(422),
            summary="Is the board still now? (for the wizard)")
def stillness(device_id: DeviceId, admin: AdminUser, session: SessionDep, seconds: float = 2.0) -> Stillness:
    """Judged from the frames that arrived in the last ``seconds``; a 422 ``capture-refused`` problem names why
    it cannot be judged (no recent frames, too few samples arrived)."""
    device = _device(session, device_id)
    if not 1.0 <= seconds <= 30.0:
        raise HTTPException(422, "seconds must be within 1..30")
    samples = service.recent_counts(session, device, seconds, None)
    prior, _ = service.current_calibration(session, device)
    cap = service.capture(samples, device, prior, min_duration_s=min(seconds, 2.0))
    service.refuse_unless_judged(cap, samples)
    g = counts_to_mps2(cap.mean_counts.reshape(1, device.n_sensors, 3), prior).ravel()
    spread = cap.max_spread_mps2
    return Stillness(still=cap.still, max_spread_mps2=None if np.isnan(spread) else spread, reason=cap.reason,
                     last_frame_at=device.last_frame_at, gravity_mps2=[round(float(v), 3) for v in g],
                     coverage=round(cap.coverage, 3), longest_gap_s=round(cap.longest_gap_s, 3),
                     frames=cap.n_samples)


# --- six-position sessions -------------------------------------------------------------------


def _session_out(row) -> SessionOut:
    remaining = [o for o in ORIENTATIONS if not row.captures.get(o, {}).get("still")]
    nxt = remaining[0] if remaining and row.status == "open" else None
    return SessionOut(id=row.id, device_id=row.device_id, status=row.status, created_by=row.created_by,
                      created_at=row.created_at, updated_at=row.updated_at,
                      captures={k: CaptureOut(**{"verdict": "still" if v.get("still") else "moved", **v})
                                for k, v in row.captures.items()}, remaining=remaining,
                      next=nxt, instruction=INSTRUCTIONS.get(nxt) if nxt else None, result=row.result,
                      calibration_id=row.calibration_id)


def _open_session(session, device_id: int, session_id: int):
    row = accounts.get_calibration_session(session, device_id, session_id, lock=True)
    if row is None:
        raise HTTPException(404, "no such calibration session")
    if row.status != "open":
        raise HTTPException(409, f"the session is {row.status}")
    return row


@router.post("/calibration-sessions", response_model=SessionOut, status_code=201,
             summary="Start the guided six-position procedure")
def start_session(device_id: DeviceId, admin: AdminUser, session: WriteSessionDep) -> SessionOut:
    _device(session, device_id)
    row = accounts.create_calibration_session(session, device_id, admin.username)
    session.commit()
    return _session_out(row)


@router.get("/calibration-sessions/{session_id}", response_model=SessionOut, summary="Progress of a procedure")
def get_session(device_id: DeviceId, session_id: SessionId, admin: AdminUser, session: SessionDep) -> SessionOut:
    row = accounts.get_calibration_session(session, device_id, session_id)
    if row is None:
        raise HTTPException(404, "no such calibration session")
    return _session_out(row)


def _record(session, device_id, session_id, orientation, samples_of) -> SessionOut:
    row = _open_session(session, device_id, session_id)
    device = _device(session, device_id)
    samples = samples_of(device)
    prior, _ = service.current_calibration(session, device)
    capture = service.capture(samples, device, prior)
    service.refuse_unless_judged(capture, samples)  # too few samples: refused, an earlier capture is kept
    cap = capture.to_json()
    if cap["max_spread_mps2"] != cap["max_spread_mps2"]:  # NaN is not JSON
        cap["max_spread_mps2"] = None
    accounts.save_calibration_session(session, row,
                                      captures={**row.captures, orientation: {**cap, "source": samples.source}})
    session.commit()
    return _session_out(row)


@router.post("/calibration-sessions/{session_id}/captures/{orientation}", response_model=SessionOut,
             responses=responses(409), summary="Capture one position from the board's recent frames")
def capture_frames(device_id: DeviceId, session_id: SessionId, orientation: Orientation, body: RecentFrames,
                   admin: AdminUser, session: WriteSessionDep) -> SessionOut:
    return _record(session, device_id, session_id, orientation,
                   lambda device: service.recent_counts(session, device, body.seconds, body.end_at))


@router.post("/calibration-sessions/{session_id}/captures/{orientation}/upload", response_model=SessionOut,
             responses=responses(409), summary="Capture one position from an uploaded recording (CSV of counts)")
def capture_upload(device_id: DeviceId, session_id: SessionId, orientation: Orientation, admin: AdminUser,
                   session: WriteSessionDep, file: Annotated[UploadFile, File()]) -> SessionOut:
    data = file.file.read(service.MAX_UPLOAD_BYTES + 1)
    return _record(session, device_id, session_id, orientation,
                   lambda device: service.uploaded_counts(data, file.filename or "", device))


def _capture_obj(d: dict) -> StillCapture:
    return StillCapture(mean_counts=np.asarray(d["mean_counts"]), std_counts=np.asarray(d["std_counts"]),
                        n_samples=d["n_samples"], duration_s=d["duration_s"],
                        max_spread_mps2=d["max_spread_mps2"] if d["max_spread_mps2"] is not None else float("nan"),
                        still=d["still"], reason=d["reason"], coverage=d.get("coverage", 1.0),
                        longest_gap_s=d.get("longest_gap_s", 0.0),
                        verdict=d.get("verdict", "still" if d["still"] else "moved"))


@router.post("/calibration-sessions/{session_id}/fit", response_model=NewVersion, status_code=201,
             responses=responses(409), summary="Fit offsets, gains and misalignment; store a new version")
def fit(device_id: DeviceId, session_id: SessionId, body: FitIn, admin: AdminUser, session: WriteSessionDep
        ) -> NewVersion:
    row = _open_session(session, device_id, session_id)
    device = _device(session, device_id)
    missing = [o for o in ORIENTATIONS if not row.captures.get(o, {}).get("still")]
    if missing:
        raise HTTPException(409, f"positions missing or not still: {', '.join(missing)}")
    captures = {o: _capture_obj(row.captures[o]) for o in ORIENTATIONS}
    try:
        result = fit_six_position(captures, device.sampling_hz, body.separation_m or device.separation_m)
    except ValueError as exc:
        raise InputError(str(exc), field="captures") from None
    quality = {"method": "six_position", "session_id": row.id, "residuals": result.residuals,
               "max_residual_mps2": result.max_residual_mps2,
               "max_spread_mps2": max(c.max_spread_mps2 for c in captures.values()), "by": admin.username}
    cal_row, n = service.store_version(session, device, result.calibration, quality=quality,
                                       effective_from=body.effective_from, note=body.note, requeue=body.requeue,
                                       mount=body.mount)
    accounts.save_calibration_session(session, row, status="fitted", calibration_id=cal_row.id,
                                      result={"version": cal_row.version, **quality})
    session.commit()
    return _new_version(cal_row, n)


@router.post("/calibration-sessions/{session_id}/discard", response_model=SessionOut, responses=responses(409),
             summary="Abandon the procedure")
def discard(device_id: DeviceId, session_id: SessionId, admin: AdminUser, session: WriteSessionDep) -> SessionOut:
    row = _open_session(session, device_id, session_id)
    accounts.save_calibration_session(session, row, status="discarded")
    session.commit()
    return _session_out(row)


@router.post("/calibrations/separation", response_model=SeparationOut, responses=responses(409),
             summary="Sensor separation from turns recorded in a span of the board's frames")
def separation(device_id: DeviceId, body: SeparationIn, admin: AdminUser, session: WriteSessionDep) -> SeparationOut:
    device = _device(session, device_id)
    if device.n_sensors != 2:
        raise HTTPException(409, "a one-sensor board has no separation")
    if not (0 < (body.end_at - body.start_at).total_seconds() <= 600):
        raise HTTPException(422, "the span must be positive and at most 10 minutes")
    frames = queries.load_frames(session, device.id, body.start_at, body.end_at)
    if len(frames.t) < device.sampling_hz:
        raise HTTPException(422, "less than a second of frames in that span")
    prior, _ = service.current_calibration(session, device, body.start_at)
    est = estimate_separation(frames.counts.reshape(-1, 2, 3), prior, device.sampling_hz)
    out = SeparationOut(**est)
    if body.apply:
        if est["separation_m"] is None:
            raise HTTPException(409, "no usable turns in that span; nothing to apply")
        cal = dataclasses.replace(prior, separation_m=est["separation_m"])
        row, n = service.store_version(session, device, cal, quality={"method": "separation", **est,
                                                                        "by": admin.username},
                                       effective_from=None, note="separation from turns", requeue=body.requeue)
        device.separation_m = est["separation_m"]
        session.commit()
        out.calibration, out.requeued_windows = CalibrationOut.model_validate(row), n
    return out
