"""A board's raw recording over a time range, as files ``carewatch analyze`` reads back.

The stored frames are cut where the radio lost more than :data:`BRIDGE_S` at once, exactly as the worker
cuts them (:func:`carewatch.worker.analyse.segments`: shorter losses are bridged by linear
interpolation), and each gap-free stretch becomes one CSV with its sample times at the board's rate (epoch
seconds, so they match the API's times), next to the calibration in force at its start as
``NAME.cal.json``.  The paper's boards are written in raw counts (``t,a1x,…``); the IMU board in SI units
(``t,ax,ay,az,gx,gy,gz``, m/s² and rad/s, converted with its calibration), the format of an IMU file.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from carewatch.ingest.repository import Frames
from carewatch.signal.boards import BoardSpec
from carewatch.signal.calibration import counts_to_mps2
from carewatch.signal.types import Calibration
from carewatch.worker.analyse import segments

BRIDGE_S = 0.5
MIN_SEGMENT_S = 1.0
"""Stretches shorter than this are left out: ``analyze`` needs more than a handful of samples."""


@dataclass(frozen=True)
class RecordingFile:
    """One file of an export: its name in the archive and its bytes."""

    name: str
    data: bytes


def _stamp(at: datetime) -> str:
    return at.astimezone(UTC).strftime("%Y%m%dT%H%M%SZ")


def recording_files(
    frames: Frames,
    *,
    serial_number: str,
    spec: BoardSpec,
    sampling_hz: float,
    calibration_at: Callable[[datetime], Calibration],
) -> list[RecordingFile]:
    """CSV and calibration files of the gap-free stretches of ``frames``; ``calibration_at(datetime)`` gives the
    calibration in force at an instant."""
    files: list[RecordingFile] = []
    for t, counts in segments(frames, sampling_hz, MIN_SEGMENT_S, bridge_s=BRIDGE_S):
        start = datetime.fromtimestamp(float(t[0]), UTC)
        calibration = calibration_at(start)
        name = f"{serial_number}_{_stamp(start)}"
        files.append(RecordingFile(f"{name}.csv", _csv(t, counts, spec, calibration)))
        files.append(RecordingFile(f"{name}.cal.json", (json.dumps(calibration.to_json(), indent=2) + "\n").encode()))
    return files


def _csv(t: np.ndarray, counts: np.ndarray, spec: BoardSpec, calibration: Calibration) -> bytes:
    out = io.StringIO()
    out.write(",".join(["t", *spec.channel_names]) + "\n")
    if spec.has_gyro:
        rec = spec.recording(t, counts, calibration)
        acc = counts_to_mps2(rec.samples, calibration)[:, 0]
        assert rec.gyro_radps is not None  # a board with a gyroscope
        np.savetxt(out, np.column_stack([t, acc, rec.gyro_radps]), fmt=["%.6f"] + ["%.6f"] * 6, delimiter=",")
    else:
        width = spec.n_channels
        np.savetxt(out, np.column_stack([t, counts[:, :width]]), fmt=["%.6f"] + ["%d"] * width, delimiter=",")
    return out.getvalue().encode()


def zip_files(files: list[RecordingFile]) -> bytes:
    """The files in one ZIP archive (deflated)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for f in files:
            archive.writestr(f.name, f.data)
    return buffer.getvalue()
