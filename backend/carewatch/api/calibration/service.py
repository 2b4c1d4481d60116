"""Captures from a board's recent frames or an uploaded recording, fits, and new calibration versions."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, replace
from datetime import datetime, timedelta

import numpy as np
from fastapi import HTTPException
from sqlalchemy.orm import Session

from carewatch.api.problems import TYPE_BASE
from carewatch.errors import InputError
from carewatch.readers import read_recording
from carewatch.signal.calibrate import DATA_VERDICTS, StillCapture, capture_still, check_plausible
from carewatch.signal.types import Calibration
from carewatch.store import queries, registry
from carewatch.store.models import Device, utcnow
from carewatch.signal.calibration import calibration_from_document

MAX_UPLOAD_BYTES = 16 * 1024 * 1024


def current_calibration(session: Session, device: Device, at: datetime | None = None) -> tuple[Calibration, int | None]:
    row = queries.calibration_at(session, device.id, at or utcnow())
    cal = calibration_from_document(row.document if row else None, device.n_sensors, device.sampling_hz,
                                    device.separation_m, row.version if row else None)
    return cal, (row.version if row else None)


LIVE_MAX_SILENCE_S = 5.0
"""A board whose newest frame is older than this has no recent frames (the gateway forwards about once a second)."""
PROBLEM_TYPE = TYPE_BASE + "capture-refused"


class CaptureRefused(HTTPException):
    """422 problem ``…/problems/capture-refused``: the frames cannot show whether the board is still.

    ``refusal`` is a code (``no_frames``, ``stale``, ``too_short``, ``long_gap``,
    ``low_coverage``, ``moved``); ``detail`` says the same in words; figures
    such as ``coverage``, ``longest_gap_s``, ``silent_s`` are extension members.
    """

    def __init__(self, refusal: str, detail: str, **figures) -> None:
        super().__init__(422, {"type": PROBLEM_TYPE, "detail": detail, "refusal": refusal, **figures})
        self.refusal = refusal


@dataclass
class Samples:
    """The samples of a capture: counts (n, n_sensors, 3), their sample instants in a span of ``span_samples``."""

    counts: np.ndarray
    index: np.ndarray | None
    span_samples: int | None
    source: dict


def recent_counts(session: Session, device: Device, seconds: float, end_at: datetime | None) -> Samples:
    """The frames that arrived of the last ``seconds`` before ``end_at`` (default: the newest frame, if recent).

    Without ``end_at`` the newest frame must be at most :data:`LIVE_MAX_SILENCE_S`
    old (a board that stopped sending is not captured from its old frames).
    Frames lost on the radio are simply missing samples; whether enough
    arrived is :func:`carewatch.signal.calibrate.capture_still`'s to judge.
    """
    end = end_at or device.last_frame_at
    if end is None:
        raise CaptureRefused("no_frames", "the board has sent no frames yet; switch it on and check its gateway",
                             last_frame_at=None)
    if end_at is None:
        silent = (utcnow() - end).total_seconds()
        if silent > LIVE_MAX_SILENCE_S:
            raise CaptureRefused(
                "stale", f"no frames for {silent:.0f} s (the newest at {end:%H:%M:%S} UTC); switch the board on and "
                         "check its gateway, or give end_at to capture an earlier span",
                silent_s=round(silent, 1), last_frame_at=end)
    fs = device.sampling_hz
    span = max(2, int(round(seconds * fs)))
    first = end - timedelta(seconds=(span - 1) / fs)  # the span's first sample instant; the last is at ``end``
    half = timedelta(seconds=0.5 / fs)
    frames = queries.load_frames(session, device.id, first - half, end + half)
    if len(frames.t) == 0:
        raise CaptureRefused("no_frames", f"no frames in the {seconds:g} s before {end.isoformat()}",
                             last_frame_at=device.last_frame_at)
    # instants from the board's sequence numbers (exact), anchored at the newest frame's time
    newest = min(span - 1, max(0, int(round((frames.t[-1] - first.timestamp()) * fs))))
    index = frames.seq - frames.seq[-1] + newest
    keep = index >= 0
    index, counts = index[keep], frames.counts[keep]
    source = {"source": "frames", "start_at": first.isoformat(), "end_at": end.isoformat(), "frames": int(len(index)),
              "expected": span}
    return Samples(counts.reshape(len(index), device.n_sensors, 3), index, span, source)


def refuse_unless_judged(cap: StillCapture, samples: Samples) -> None:
    """A capture whose samples cannot say whether the board was still is refused (nothing recorded)."""
    if cap.verdict in DATA_VERDICTS:
        raise CaptureRefused(cap.verdict, cap.reason, coverage=round(cap.coverage, 3),
                             longest_gap_s=round(cap.longest_gap_s, 3), frames=cap.n_samples,
                             expected=samples.span_samples or cap.n_samples)


def uploaded_counts(data: bytes, filename: str, device: Device) -> Samples:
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
    return Samples(rec.samples, None, None,
                   {"source": "upload", "filename": filename[:200], "frames": int(len(rec.samples))})


def capture(samples: Samples, device: Device, prior: Calibration, *, min_duration_s: float = 2.0) -> StillCapture:
    """Statistics of a capture and whether the board was still (:func:`carewatch.signal.calibrate.capture_still`)."""
    return capture_still(samples.counts, device.sampling_hz, index=samples.index, span_samples=samples.span_samples,
                         prior=prior, min_duration_s=min_duration_s)


def store_version(session: Session, device: Device, cal: Calibration, *, quality: dict, note: str | None,
                  effective_from: datetime | None, requeue: bool, mount: str | None = None):
    """Write the next calibration version; optionally re-queue the windows it affects.

    The version's ``mount`` is ``mount`` when given, else the current version's: a recalibration
    never moves a board from the foot to the body pipeline by itself.
    """
    cal = replace(cal, mount=mount or current_calibration(session, device)[0].mount)
    check_plausible(cal)  # InputError (422 naming the channel and value): nothing stored
    effective = effective_from or utcnow()
    row = queries.add_calibration(session, device.id, cal.to_json(), effective_from=effective, quality=quality,
                                  note=note)
    requeued = registry.requeue_windows(session, device.id, effective, utcnow()) if requeue else 0
    return row, requeued
