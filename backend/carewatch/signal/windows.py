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


def group_mean(values: np.ndarray, factor: int) -> np.ndarray:
    """Mean of each group of ``factor`` rows (the last group padded with its final row)."""
    if factor == 1:
        return values
    padded = np.concatenate([values, np.repeat(values[-1:], -len(values) % factor, axis=0)])
    return padded.reshape(-1, factor, *values.shape[1:]).mean(axis=1)


def group_any(mask: np.ndarray, factor: int) -> np.ndarray:
    """True for each group of ``factor`` samples containing a True."""
    if factor == 1:
        return mask
    padded = np.concatenate([mask, np.zeros(-len(mask) % factor, dtype=bool)])
    return np.asarray(padded.reshape(-1, factor).any(axis=1))  # 2-D: an array, not np.bool


def release_mapped_rows(array: np.ndarray, lo: int, hi: int) -> None:
    """Tell the kernel that rows ``lo..hi`` of a read-only memory-mapped ``array`` are done with.

    A day streamed block by block through a mapped file would otherwise keep
    every page it read resident (and counted in the process's memory) until
    the end; dropped pages are read from the file again if ever touched.
    Anything but a read-only :class:`numpy.memmap` is left alone.
    """
    if not isinstance(array, np.memmap) or array.mode != "r" or hi <= lo or not array.flags.c_contiguous:
        return
    import ctypes
    import mmap

    row = array.strides[0]
    start = array.ctypes.data + lo * row
    first = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE  # whole pages inside the rows only
    last = (array.ctypes.data + hi * row) // mmap.PAGESIZE * mmap.PAGESIZE
    if last > first:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.madvise(ctypes.c_void_p(first), ctypes.c_size_t(last - first), mmap.MADV_DONTNEED)
