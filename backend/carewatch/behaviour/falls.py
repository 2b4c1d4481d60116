"""Threshold fall detector: impact, then a changed posture, then lying still.

A fall is reported when three things happen in order:

1. **Impact** -- the magnitude of the specific force exceeds
   ``impact_threshold_g``.  Falls hit 3-8 g at the body; our board clips each
   axis at ±3 g, so the magnitude saturates near 5.2 g and a clipped impact
   may read only ~2.5 g.  The default 2.0 g leaves a margin below that.
   Above-threshold samples closer than ``impact_merge_s`` form one impact
   whose time is that of its largest sample.
2. **Orientation change** -- the angle between the gravity direction (mean
   specific force direction) in a window ending ``gap_before_s`` before the
   impact and in the window after it exceeds ``orientation_change_deg``.
   Upright to lying is ~90°; sitting down tilts a waist/trunk sensor by
   well under 45°, hence 45°.
3. **Stillness** -- starting ``settle_s`` after the impact, the activity
   (root of the summed per-axis variances of the specific force) over
   ``still_after_s`` stays below ``still_threshold_g``.  Lying with small
   limb movements is a few hundredths of a g, walking 0.2 g or more.

Recordings that end early: when fewer than ``still_after_s`` seconds
follow ``impact + settle_s``, the stillness and the after-posture are judged
on what is there, provided at least ``min_after_s`` seconds remain (the
window is moved back towards the impact, never before ``impact +
min_settle_s``); the event's ``still_after_s`` then reports the shorter
duration actually observed.  With less data than that after the impact the
candidate is dropped: there is no evidence of lying.  The before-window is
likewise shortened at the start of a recording (at least ``min_before_s``).

Sitting down quickly and jumping give impacts without a lying posture;
lying down slowly gives the posture without an impact; jogging and stumbling
give impacts followed by movement.  None of them is a fall.
"""

from __future__ import annotations

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2


class FallDetector:
    """Detect falls in a specific-force signal (gaitmap-style estimator).

    Parameters
    ----------
    impact_threshold_g : float
        Minimum peak of |a| for an impact, in g.
    impact_merge_s : float
        Above-threshold samples closer than this (s) belong to one impact.
    orientation_change_deg : float
        Minimum angle between the gravity direction before and after, in °.
    before_s : float
        Length of the before-window, in s.
    gap_before_s : float
        Gap between the end of the before-window and the impact, in s (skips
        the descent).
    settle_s : float
        Time from the impact to the start of the stillness window, in s.
    still_after_s : float
        Length of the stillness (and after-posture) window, in s.
    still_threshold_g : float
        Maximum activity (root of summed per-axis variances) when still, in g.
    min_after_s : float
        Least post-impact data, in s, to judge a recording that ends early.
    min_settle_s : float
        Earliest start of a shortened stillness window after the impact, in s.
    min_before_s : float
        Least data before the impact, in s, for the before-posture.

    Attributes
    ----------
    events_ : list of dict
        After :meth:`detect`: one dict per fall with ``type`` ("fall"),
        ``t`` (impact time, s from the first sample), ``peak_g`` (peak |a|,
        g), ``orientation_change_deg`` (°), ``still_after_s`` (s of stillness
        window observed) and ``activity_after_g`` (g).
    n_candidates_ : int
        Number of impacts examined.
    """

    def __init__(
        self,
        *,
        impact_threshold_g: float = 2.0,
        impact_merge_s: float = 0.25,
        orientation_change_deg: float = 45.0,
        before_s: float = 1.5,
        gap_before_s: float = 1.0,
        settle_s: float = 1.0,
        still_after_s: float = 2.0,
        still_threshold_g: float = 0.1,
        min_after_s: float = 0.5,
        min_settle_s: float = 0.3,
        min_before_s: float = 0.25,
    ) -> None:
        self.impact_threshold_g = impact_threshold_g
        self.impact_merge_s = impact_merge_s
        self.orientation_change_deg = orientation_change_deg
        self.before_s = before_s
        self.gap_before_s = gap_before_s
        self.settle_s = settle_s
        self.still_after_s = still_after_s
        self.still_threshold_g = still_threshold_g
        self.min_after_s = min_after_s
        self.min_settle_s = min_settle_s
        self.min_before_s = min_before_s

    def detect(self, acc_mps2: np.ndarray, sampling_hz: float) -> "FallDetector":
        """Find falls in ``acc_mps2``.

        Parameters
        ----------
        acc_mps2 : numpy.ndarray
            ``(n, 3)`` specific force in the board frame, m/s² (the average
            of the two sensors).
        sampling_hz : float
            Sampling rate in Hz.

        Returns
        -------
        FallDetector
            ``self``, with ``events_`` and ``n_candidates_`` set.
        """
        acc = np.asarray(acc_mps2, dtype=np.float64)
        if acc.ndim != 2 or acc.shape[1] != 3:
            raise ValueError(f"acc_mps2 must have shape (n, 3), got {acc.shape}")
        if not sampling_hz > 0:
            raise ValueError(f"sampling_hz must be > 0, got {sampling_hz!r}")
        fs = float(sampling_hz)
        mag2 = np.einsum("ij,ij->i", acc, acc)
        peaks, peak_g = self._impacts(mag2, fs)
        self.n_candidates_ = len(peaks)
        self.events_ = []
        if len(peaks) == 0:
            return self
        stats = _BlockStats(acc, mag2, max(1, int(round(BLOCK_S * fs))))
        features = self._features(stats, fs, peaks)
        is_fall = ((features["angle"] >= self.orientation_change_deg)
                   & (features["activity_g"] <= self.still_threshold_g))
        aftermath = int(round((self.settle_s + self.still_after_s) * fs))
        busy_until = -1
        for k in np.flatnonzero(is_fall):
            if peaks[k] <= busy_until:
                continue  # a later impact of a fall already reported
            busy_until = peaks[k] + aftermath
            self.events_.append({
                "type": "fall",
                "t": peaks[k] / fs,
                "peak_g": float(peak_g[k]),
                "orientation_change_deg": float(features["angle"][k]),
                "still_after_s": float(features["after_s"][k]),
                "activity_after_g": float(features["activity_g"][k]),
            })
        return self

    def _impacts(self, mag2: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
        """Group above-threshold samples of ``mag2`` (|a|², m²/s⁴) into impacts.

        Returns
        -------
        peaks : numpy.ndarray of int
            Sample index of each impact's (first) largest |a|.
        peak_g : numpy.ndarray of float
            That peak's |a| in g.
        """
        limit = (self.impact_threshold_g * STANDARD_GRAVITY_MPS2) ** 2
        above = np.flatnonzero(mag2 > limit)
        if above.size == 0:
            return above, np.empty(0)
        starts = np.concatenate(([0], np.flatnonzero(np.diff(above) > self.impact_merge_s * fs) + 1))
        values = mag2[above]
        group_max = np.maximum.reduceat(values, starts)
        is_start = np.zeros(above.size, dtype=np.int64)
        is_start[starts] = 1
        group = np.cumsum(is_start) - 1
        at_max = np.flatnonzero(values == group_max[group])
        _, first = np.unique(group[at_max], return_index=True)
        peaks = above[at_max[first]]
        return peaks, np.sqrt(mag2[peaks]) / STANDARD_GRAVITY_MPS2

    def _windows(self, n: int, fs: float, peaks: np.ndarray) -> tuple[np.ndarray, ...]:
        """Sample ranges of the before- and after-windows of every impact.

        The after-window is ``still_after_s`` long from ``settle_s`` after the
        impact; near the end of the data it ends at the last sample and, if
        shorter than ``min_after_s``, is moved back (not before
        ``min_settle_s`` after the impact).  The before-window ends
        ``gap_before_s`` before the impact and is cut at the first sample.

        Returns
        -------
        after_start, after_stop, before_start, before_stop : numpy.ndarray
            Sample indices, stops exclusive.
        enough : numpy.ndarray of bool
            Both windows hold at least their minimum duration.
        """
        def to_samples(seconds: float) -> int:
            return int(round(seconds * fs))

        need = to_samples(self.min_after_s)
        a_start = peaks + to_samples(self.settle_s)
        a_stop = np.minimum(n, a_start + to_samples(self.still_after_s))
        short = a_stop - a_start < need
        a_start = np.where(short, np.maximum(peaks + to_samples(self.min_settle_s), n - need),
                           a_start)
        a_stop = np.where(short, n, a_stop)
        b_stop = peaks - to_samples(self.gap_before_s)
        b_start = np.maximum(0, b_stop - to_samples(self.before_s))
        enough = (a_stop - a_start >= need) & (b_stop - b_start >= to_samples(self.min_before_s))
        return a_start, a_stop, b_start, b_stop, enough

    def _features(self, stats: "_BlockStats", fs: float, peaks: np.ndarray) -> dict:
        """Posture change and post-impact activity of every impact (vectorised).

        Windows are snapped outwards to blocks of ``BLOCK_S`` seconds.  Impacts
        without enough data before or after get angle 0 (never a fall).

        Returns
        -------
        dict of numpy.ndarray
            ``angle`` (°), ``activity_g`` (g) and ``after_s`` (s observed).
        """
        a_start, a_stop, b_start, b_stop, enough = self._windows(stats.n_samples, fs, peaks)
        a_lo, a_hi = stats.block_range(a_start, a_stop)
        b_lo, b_hi = stats.block_range(b_start, b_stop)
        valid = enough & (a_hi > a_lo) & (b_hi > b_lo)
        after_mean, after_var, after_n = stats.window(np.where(valid, a_lo, 0),
                                                      np.where(valid, a_hi, 1))
        before_mean, _, _ = stats.window(np.where(valid, b_lo, 0), np.where(valid, b_hi, 1))
        angle = np.where(valid, _angles_deg(before_mean, after_mean), 0.0)
        activity = np.sqrt(np.maximum(after_var, 0.0)) / STANDARD_GRAVITY_MPS2
        return {"angle": angle, "activity_g": activity, "after_s": after_n / fs}


BLOCK_S = 0.05
"""Resolution (s) of the window statistics."""


class _BlockStats:
    """Cumulative per-block sums of a signal for O(1) window statistics.

    Parameters
    ----------
    acc : numpy.ndarray
        ``(n, 3)`` signal.
    mag2 : numpy.ndarray
        ``(n,)`` squared magnitude of ``acc``.
    block : int
        Block length in samples; the last block may be shorter.
    """

    def __init__(self, acc: np.ndarray, mag2: np.ndarray, block: int) -> None:
        n = len(acc)
        full = n // block
        # Summing a block through a matrix product is several times faster
        # than a reduction over the middle axis of a (full, block, 3) view.
        selector = np.tile(np.eye(3), (block, 1))
        sums = [np.ascontiguousarray(acc[: full * block]).reshape(full, 3 * block) @ selector]
        squares = [mag2[: full * block].reshape(full, block).sum(axis=1)]
        counts = [np.full(full, block)]
        if n > full * block:
            sums.append(acc[full * block:].sum(axis=0, keepdims=True))
            squares.append(mag2[full * block:].sum(keepdims=True))
            counts.append(np.array([n - full * block]))
        self.sum = np.cumsum(np.concatenate([np.zeros((1, 3)), *sums]), axis=0)
        self.square = np.cumsum(np.concatenate([[0.0], *squares]))
        self.count = np.cumsum(np.concatenate([[0], *counts]))
        self.block = block
        self.n_samples = n

    def block_range(self, start: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Blocks covering sample ranges ``[start, stop)``, snapped outwards
        (so a window is at most one block longer at each end)."""
        n_blocks = len(self.count) - 1
        lo = np.clip(start // self.block, 0, n_blocks)
        hi = np.clip(-(-stop // self.block), 0, n_blocks)
        return lo, np.maximum(hi, lo)

    def window(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Statistics of blocks ``[lo, hi)`` (each range non-empty).

        Returns
        -------
        mean : numpy.ndarray
            ``(k, 3)`` mean vector.
        total_var : numpy.ndarray
            ``(k,)`` summed per-axis variance, ``E|a|² - |E a|²``.
        count : numpy.ndarray
            ``(k,)`` samples in the window.
        """
        count = (self.count[hi] - self.count[lo]).astype(np.float64)
        mean = (self.sum[hi] - self.sum[lo]) / count[:, None]
        total_var = (self.square[hi] - self.square[lo]) / count - np.einsum("ij,ij->i", mean, mean)
        return mean, total_var, count


def _angles_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise angle between ``(k, 3)`` vectors in degrees (0 for zero vectors)."""
    norm = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
    cos = np.einsum("ij,ij->i", u, v) / np.where(norm > 0, norm, 1.0)
    return np.where(norm > 0, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 0.0)


def detect_falls(acc_mps2: np.ndarray, sampling_hz: float, **params) -> list[dict]:
    """Detect falls with a :class:`FallDetector` configured by ``params``.

    Parameters
    ----------
    acc_mps2 : numpy.ndarray
        ``(n, 3)`` specific force in m/s².
    sampling_hz : float
        Sampling rate in Hz.
    **params
        Keyword arguments of :class:`FallDetector`.

    Returns
    -------
    list of dict
        The detector's ``events_``.
    """
    return FallDetector(**params).detect(acc_mps2, sampling_hz).events_
