"""Stage 7: bouts of movement (with the travel pattern of each, stage 8)."""

from __future__ import annotations

import numpy as np

from carewatch.signal.patterns import DEFAULT_HEADING_SOURCE, classify_path
from carewatch.signal.results import Bout, BoutPath
from carewatch.signal.windows import drop_short_runs, runs


def moving_runs(still: np.ndarray, sampling_hz: float, min_rest_s: float = 0.5, min_bout_s: float = 1.0) -> np.ndarray:
    """Bouts as half-open sample runs.

    Rests shorter than ``min_rest_s`` inside movement are not rests (a
    moment of balance mid-walk); movements shorter than ``min_bout_s`` are
    not bouts (a shuffle of the feet).
    """
    rest = drop_short_runs(still, int(round(min_rest_s * sampling_hz)))
    moving = drop_short_runs(~rest, int(round(min_bout_s * sampling_hz)))
    return runs(moving)


def bout_summary(
    bounds: np.ndarray,
    speed_mps: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    sampling_hz: float,
    t0_s: float = 0.0,
    path_hz: float = 4.0,
    heading_source: str = DEFAULT_HEADING_SOURCE,
) -> list[Bout]:
    """Start, end, mean speed, distance, a decimated path and the travel pattern of each bout.

    Parameters
    ----------
    bounds : numpy.ndarray
        ``(k, 2)`` half-open sample runs of the bouts (:func:`moving_runs`).
    speed_mps : numpy.ndarray
        Horizontal speed per sample, m/s.
    x_m, y_m : numpy.ndarray
        Horizontal position per sample, m (world frame).
    sampling_hz : float
        Sampling rate of the series, Hz.
    t0_s : float
        Time of the first sample, s; bout times are ``t0_s`` plus the offset.
    path_hz : float
        Rate of the decimated path, Hz; its pattern is classified from it
        (:func:`~carewatch.signal.patterns.classify_path`).
    heading_source : str
        Where the path's heading came from (its confidence is that source's).

    Returns
    -------
    list of Bout
    """
    step = max(1, int(round(sampling_hz / path_hz)))
    bouts = []
    for start, stop in bounds:
        segment = slice(start, stop)
        duration_s = (stop - start) / sampling_hz
        distance_m = float(np.sum(speed_mps[segment], dtype=np.float64) / sampling_hz)
        picks = np.unique(np.append(np.arange(start, stop, step), stop - 1))
        path = BoutPath(
            t_s=tuple(float(round(t0_s + i / sampling_hz, 3)) for i in picks),
            x_m=tuple(round(float(v), 4) for v in x_m[picks]),
            y_m=tuple(round(float(v), 4) for v in y_m[picks]),
        )
        pattern, confidence = classify_path(
            np.array(path.t_s), np.array(path.x_m), np.array(path.y_m), heading_source=heading_source
        )
        bouts.append(
            Bout(
                start_s=float(t0_s + start / sampling_hz),
                end_s=float(t0_s + stop / sampling_hz),
                mean_speed_mps=float(distance_m / duration_s),
                distance_m=distance_m,
                path=path,
                pattern=pattern,
                confidence=float(confidence),
                heading_source=heading_source,
            )
        )
    return bouts
