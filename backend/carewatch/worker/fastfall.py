"""Fast fall path: judge impacts in newly ingested frames without waiting for windows.

Each board has a cursor (``fall_scans.scanned_until``): impacts before it
have been judged.  A scan reads the frames from ``cursor - before_s`` to the
newest frame, runs the fall detector on the board-frame average of the
sensors, keeps falls at or after the cursor whose evidence window is
complete (``required_after_s`` of frames after the impact), raises their
alerts and moves the cursor to ``newest - required_after_s``.  The window
analysis later finds the same falls; they merge into the same alert.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np

from carewatch.ingest.repository import Frames
from carewatch.signal.boards import BoardSpec
from carewatch.signal.calibration import compensate_misalignment, counts_to_mps2
from carewatch.signal.falls import FallDetector
from carewatch.signal.types import Calibration
from carewatch.worker.analyse import segments


def required_after_s(detector: FallDetector) -> float:
    """Seconds of frames after an impact that the detector's full evidence needs."""
    return detector.settle_s + max(detector.lying_after_s, detector.still_after_s) + 0.25


def before_s(detector: FallDetector) -> float:
    """Seconds of frames before an impact that the detector looks at."""
    return detector.before_s + detector.gap_before_s + 1.0


@dataclass
class ScanResult:
    falls: list[dict[str, Any]]
    scanned_until: datetime


def board_average_mps2(counts: np.ndarray, spec: BoardSpec, calibration: Calibration) -> np.ndarray:
    """(n, 3) board-frame average of the accelerometers' specific force, m/s² (a gyroscope's channels are not read)."""
    n_sensors = spec.accelerometers
    acc = counts_to_mps2(counts[:, : 3 * n_sensors].reshape(-1, n_sensors, 3), calibration)
    if n_sensors == 2 and calibration.misalignment_rad:
        acc[:, 1] = compensate_misalignment(acc[:, 1], calibration.misalignment_rad)
    return acc.mean(axis=1)


def scan(
    frames: Frames,
    *,
    cursor: datetime,
    spec: BoardSpec,
    sampling_hz: float,
    calibration: Calibration,
    detector: FallDetector,
) -> ScanResult:
    """Falls with impacts in ``[cursor, newest - required_after_s]`` and the new cursor."""
    if len(frames.t) == 0:
        return ScanResult([], cursor)
    after = required_after_s(detector)
    horizon = float(frames.t[-1]) - after
    c = cursor.timestamp()
    if horizon <= c:
        return ScanResult([], cursor)
    falls = []
    for seg_t, seg_counts in segments(frames, sampling_hz, min_s=2.0):
        acc = board_average_mps2(seg_counts, spec, calibration)
        t_first = float(seg_t[0])
        for fall in detector.detect(acc, sampling_hz).falls_:
            at = t_first + fall.t_s
            if c <= at <= horizon:
                falls.append({**fall.as_dict(), "t": at, "at": datetime.fromtimestamp(at, UTC), "path": "fast"})
    return ScanResult(falls, datetime.fromtimestamp(horizon, UTC))


def scan_range(cursor: datetime, newest: datetime, detector: FallDetector) -> tuple[datetime, datetime]:
    """Frames to read for a scan from ``cursor``."""
    return cursor - timedelta(seconds=before_s(detector)), newest + timedelta(seconds=1)


def impact_before_silence(
    frames: Frames, *, spec: BoardSpec, sampling_hz: float, calibration: Calibration, detector: FallDetector
) -> datetime | None:
    """The impact of a fall in the last ``required_after_s`` of a board's frames, judged on whatever evidence
    followed it, or None.

    For a board that fell silent: the fast path judges only impacts with complete evidence behind them,
    and one the silence cut short is never judged there.  The detector accepts evidence down to its
    ``min_after_s``.
    """
    if len(frames.t) == 0:
        return None
    since = float(frames.t[-1]) - required_after_s(detector)
    newest = None
    for seg_t, seg_counts in segments(frames, sampling_hz, min_s=2.0):
        acc = board_average_mps2(seg_counts, spec, calibration)
        for fall in detector.detect(acc, sampling_hz).falls_:
            at = float(seg_t[0]) + fall.t_s
            if at >= since and (newest is None or at > newest):
                newest = at
    return datetime.fromtimestamp(newest, UTC) if newest is not None else None
