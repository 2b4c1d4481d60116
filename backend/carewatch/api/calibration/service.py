"""Captures from a board's recent frames or an uploaded recording, fits, and new calibration versions."""

from __future__ import annotations

import os
import tempfile
from datetime import datetime, timedelta, timezone

import numpy as np
from sqlalchemy.orm import Session

from carewatch.errors import InputError
from carewatch.readers import read_recording
from carewatch.signal.calibrate import capture_still
from carewatch.signal.types import Calibration
from carewatch.store import queries, registry
from carewatch.store.models import Device, utcnow
from carewatch.worker.analyse import calibration_from_document

MAX_UPLOAD_BYTES = 16 * 1024 * 1024


def current_calibration(session: Session, device: Device, at: datetime | None = None) -> tuple[Calibration, int | None]:
    row = queries.calibration_at(session, device.id, at or utcnow())
    cal = calibration_from_document(row.document if row else None, device.n_sensors, device.sampling_hz,
                                    device.separation_m, row.version if row else None)
    return cal, (row.version if row else None)


def recent_counts(session: Session, device: Device, seconds: float, end_at: datetime | None) -> tuple[np.ndarray, dict]:
    """Counts (n, n_sensors, 3) of the last ``seconds`` before ``end_at`` (default: the newest frame)."""
    end = end_at or device.last_frame_at
    if end is None:
        raise InputError("the board has sent no frames yet", field="end_at")
    frames = queries.load_frames(session, device.id, end - timedelta(seconds=seconds), end + timedelta(microseconds=1))
    if len(frames.t) == 0:
        raise InputError("no frames in that span", field="end_at")
    if np.any(np.diff(frames.seq) != 1):
        raise InputError("frames missing in that span (a radio gap); capture again", field="end_at")
    source = {"source": "frames", "start_at": datetime.fromtimestamp(frames.t[0], timezone.utc).isoformat(),
              "end_at": end.isoformat(), "frames": int(len(frames.t))}
    return frames.counts.reshape(len(frames.t), device.n_sensors, 3), source


def uploaded_counts(data: bytes, filename: str, device: Device) -> tuple[np.ndarray, dict]:
    """Counts of an uploaded CSV recording (``t,a1x,…`` in raw counts, as ``carewatch.readers`` reads)."""
    if len(data) > MAX_UPLOAD_BYTES:
        raise InputError(f"upload larger than {MAX_UPLOAD_BYTES} bytes", field="file")
    suffix = ".csv.gz" if filename.endswith(".gz") else ".csv"
    fd, path = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        try:
            rec = read_recording(path, units="counts")
        except InputError as exc:
            raise InputError(exc.detail.replace(path, filename), field="file") from None
        except (ValueError, OSError, EOFError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the recording: {exc}", field="file") from None
    finally:
        os.unlink(path)
    if rec.samples.shape[1] != device.n_sensors:
        raise InputError(f"recording has {rec.samples.shape[1]} sensors, the board {device.n_sensors}", field="file")
    if abs(rec.sampling_hz - device.sampling_hz) > 0.05 * device.sampling_hz:
        raise InputError(f"recording at {rec.sampling_hz:g} Hz, the board samples at {device.sampling_hz:g} Hz",
                         field="file")
    return rec.samples, {"source": "upload", "filename": filename[:200], "frames": int(len(rec.samples))}


def capture(counts: np.ndarray, device: Device, prior: Calibration) -> dict:
    return capture_still(counts, device.sampling_hz, prior=prior).to_json()


def store_version(session: Session, device: Device, cal: Calibration, *, quality: dict, note: str | None,
                  effective_from: datetime | None, requeue: bool):
    """Write the next calibration version; optionally re-queue the windows it affects."""
    effective = effective_from or utcnow()
    row = queries.add_calibration(session, device.id, cal.to_json(), effective_from=effective, quality=quality,
                                  note=note)
    requeued = registry.requeue_windows(session, device.id, effective, utcnow()) if requeue else 0
    return row, requeued
