"""Stage 7: bouts of movement."""

from __future__ import annotations

import numpy as np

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
) -> list[dict]:
    """Start, end, mean speed, distance and a decimated path of each bout.

    Times are seconds from the recording start plus ``t0_s``; the path is
    sampled at ``path_hz`` (positions in m, world frame).
    """
    step = max(1, int(round(sampling_hz / path_hz)))
    bouts = []
    for start, stop in bounds:
        segment = slice(start, stop)
        duration_s = (stop - start) / sampling_hz
        distance_m = float(np.sum(speed_mps[segment], dtype=np.float64) / sampling_hz)
        picks = np.unique(np.append(np.arange(start, stop, step), stop - 1))
        bouts.append(
            {
                "start": t0_s + start / sampling_hz,
                "end": t0_s + stop / sampling_hz,
                "mean_speed": distance_m / duration_s,
                "distance_m": distance_m,
                "path": {
                    "t": [round(t0_s + i / sampling_hz, 3) for i in picks],
                    "x": [round(float(v), 4) for v in x_m[picks]],
                    "y": [round(float(v), 4) for v in y_m[picks]],
                },
            }
        )
    return bouts
