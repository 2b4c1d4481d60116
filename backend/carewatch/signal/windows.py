"""Moving-window statistics and run handling shared by the stages."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import butter, sosfiltfilt


def window_samples(window_s: float, sampling_hz: float) -> int:
    """Odd window length in samples, at least 3."""
    n = max(3, int(round(window_s * sampling_hz)))
    return n | 1


def moving_mean(x: np.ndarray, size: int) -> np.ndarray:
    """Centred moving mean along axis 0 (edges use the nearest value)."""
    return uniform_filter1d(x, size=size, axis=0, mode="nearest")


def moving_std(x: np.ndarray, size: int) -> np.ndarray:
    """Centred moving standard deviation along axis 0."""
    mean = moving_mean(x, size)
    mean_sq = moving_mean(x * x, size)
    return np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))


def runs(mask: np.ndarray) -> np.ndarray:
    """Start/stop indices of the True runs of a boolean mask.

    Returns
    -------
    ndarray, shape (k, 2)
        Half-open ``[start, stop)`` index pairs, in time order.
    """
    padded = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return edges.reshape(-1, 2)


def mask_from_runs(run_bounds: np.ndarray, n: int) -> np.ndarray:
    """Boolean mask of length n that is True inside the given runs."""
    delta = np.zeros(n + 1, dtype=np.int32)
    if len(run_bounds):
        np.add.at(delta, run_bounds[:, 0], 1)
        np.add.at(delta, run_bounds[:, 1], -1)
    return np.cumsum(delta[:-1]) > 0


def drop_short_runs(mask: np.ndarray, min_samples: int) -> np.ndarray:
    """Remove True runs shorter than ``min_samples``."""
    bounds = runs(mask)
    keep = bounds[(bounds[:, 1] - bounds[:, 0]) >= min_samples]
    return mask_from_runs(keep, len(mask))


def shrink_runs(run_bounds: np.ndarray, margin: int, keep_within: tuple[int, int] | None = None) -> np.ndarray:
    """Shrink each run by ``margin`` samples at both ends; drop emptied runs.

    Ends that touch ``keep_within`` (the signal's own first/last index) stay.
    """
    shrunk = run_bounds + np.array([margin, -margin])
    if keep_within is not None and len(run_bounds):
        shrunk[run_bounds[:, 0] == keep_within[0], 0] = keep_within[0]
        shrunk[run_bounds[:, 1] == keep_within[1], 1] = keep_within[1]
    return shrunk[shrunk[:, 1] > shrunk[:, 0]]


@lru_cache(maxsize=64)
def _butter_lowpass(cutoff_hz: float, sampling_hz: float) -> np.ndarray:
    return butter(2, min(cutoff_hz, 0.45 * sampling_hz), fs=sampling_hz, output="sos")


def lowpass(x: np.ndarray, sampling_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low-pass along axis 0.

    The cut-off is capped below Nyquist so the same settings work at any rate.
    """
    if len(x) <= 15:
        return x.copy()
    return sosfiltfilt(_butter_lowpass(float(cutoff_hz), float(sampling_hz)), x, axis=0)
