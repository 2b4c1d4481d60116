"""Threshold fall detector: upright, impact, then lying (still or not).

A fall takes a person from an upright posture (standing, walking, sitting:
trunk or foot in its normal orientation) to lying, with an impact on the
way.  Posture is measured as the *tilt*: the angle between the gravity
direction (the mean specific force over a window, which averages out the
dynamic part of movements) and ``upright_direction``, the board-frame unit
vector that points up when the wearer stands.  That vector is a property of
how the device is worn, like a calibration: board z, ``(0, 0, 1)``, for our
slipper board; ``(0, -1, 0)`` for the SisFall waist device.

Every impact is judged on four measurements:

1. **Impact** -- the peak of |a| (specific force magnitude).  Above-threshold
   samples closer than ``impact_merge_s`` form one impact, timed at its
   largest sample.  A body that hits the floor is decelerated from 2-4 m/s
   within centimetres: 3-8 g at the body, but our board clips each axis at
   ±3 g, so the magnitude saturates near 5.2 g and a clipped impact may read
   only ~2.5 g; ``impact_threshold_g`` = 2.0 g leaves a margin below that.
2. **Posture before** -- the tilt of the most upright ``posture_s``-long
   sub-window of the ``before_s`` window that ends ``gap_before_s`` before
   the impact (the gap skips the descent) must be at most
   ``upright_max_deg``.  60° means more than half of gravity still lies along
   the upright axis (cos 60° = 0.5): standing, walking and sitting tilt a
   trunk or foot sensor by 0-40° (more on a belly that pushes a waist device
   outwards), lying is near 90°.  Someone who is already lying and rolls
   over (a 2 g bump and a 70-90° turn) is therefore not falling.  Taking the
   most upright second rather than the window mean accepts a descent that
   has already begun in the window (stooping, lowering towards a chair): a
   person who is lying has been lying for the whole window.
3. **Posture after** -- over ``lying_after_s`` seconds from ``settle_s``
   after the impact (a longer window than the stillness test: a fallen person
   stays down for many seconds, and the first second carries bounces and
   rebounds): the *orientation change* (angle between the most upright
   before-sub-window and the after-window mean) and the *lying fraction*,
   the share of ``posture_s``-long sub-windows whose tilt is at least
   ``lying_min_deg``.
   One-second sub-windows average out limb movements at 1-2 Hz; a fraction
   of ``lying_fraction`` (0.8) tolerates brief propping-up on an arm.
4. **Stillness** -- the activity (root of the summed per-axis variances of
   the specific force) over ``still_after_s`` from ``settle_s`` after the
   impact.  Lying with small limb movements is a few hundredths of a g,
   walking 0.2 g or more.

A fall is reported when the posture before is upright, the orientation
change is at least ``orientation_change_deg`` and either

* **impact + lying** -- peak >= ``impact_threshold_g`` and the wearer stays
  lying (lying fraction >= ``lying_fraction``), moving or not: a person
  struggling on the floor, trying to get up, is lying-with-activity, and the
  posture that persists for seconds is the evidence, not stillness;
* **impact + still** -- peak >= ``impact_threshold_g`` and still: a fall
  that ends in a posture the lying test does not accept (sitting slumped on
  the floor, a tilt under ``lying_min_deg``) but with a large posture change
  and no movement afterwards; or
* **soft fall** -- peak >= ``soft_impact_threshold_g`` (1.5 g), lying
  persists and the change is at least ``soft_change_deg`` (60°, most of the
  way from upright to lying).  Falls on to a soft surface, slides from a
  chair and collapses are stopped over a longer distance, so the peak is
  lower: decelerating from v over distance d gives v²/(2d), and 1 m/s
  stopped within 10 cm is already 0.5 g on top of gravity.  The posture
  evidence must then be strong to make up for the weaker impact.  A
  controlled lie-down on a bed lowers the trunk more slowly and mostly stays
  under 1.5 g; a fast one can reach it, which is this rule's price.

Sitting down quickly and jumping give impacts without a lying posture;
lying down slowly gives the posture without an impact; jogging and stumbling
give impacts with the posture staying upright; rolling over in bed starts
from lying.  None of them is a fall.  Not detected by design: a fall out of
bed (it starts lying) and a fall that ends upright or sitting while the
person keeps moving.

Recordings that end early: when fewer than the window length follow
``impact + settle_s``, stillness and posture are judged on what is there,
provided at least ``min_after_s`` seconds remain (the window is moved back
towards the impact, never before ``impact + min_settle_s``); the event's
``still_after_s`` then reports the shorter duration actually observed.
With less data than that the candidate is dropped: there is no evidence of
lying.  The before-window is likewise shortened at the start of a recording
(at least ``min_before_s``).

How the values were chosen: all defaults come from the physical arguments
above, not from a search on SisFall.  They were, however, written after
looking at SisFall tilts and peaks (SA01/SE01: standing tilts 0-35°, lying
73-99°, soft-fall peaks ~2.0 g, quick lie-downs 1.5-1.7 g), so the data
was not unseen.  The only value changed *because of* a SisFall result is
``before_s`` = 3 s (a slow fall forward while sitting down, F10_SA01_R02,
is already tilted 66° in the 1.5 s window); it lives in
``carewatch.bench.sisfall.SISFALL_TUNED_PARAMS``, not in the defaults.

Everything is vectorised over impacts with cumulative block sums
(``BLOCK_S`` resolution), so a day at 162 Hz takes well under a second.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from carewatch.signal.algorithm import Algorithm
from carewatch.signal.results import FallEvent
from carewatch.signal.types import STANDARD_GRAVITY_MPS2

RULES = ("impact+lying", "impact+still", "soft fall")
"""Names of the rules a fall can be reported by (:attr:`FallEvent.rule`)."""
FALL_PREFILTER_G = 1.2
"""An impact lifts the (group-averaged) magnitude above this: well below the detector's impact thresholds."""
FALL_CONTEXT_S = 15.0
"""Seconds around each possible impact that the detector sees (its look-back and look-ahead, with margin)."""


class FallDetector(Algorithm):
    """Detect falls in a specific-force signal (gaitmap-style estimator).

    Parameters
    ----------
    upright_direction : sequence of 3 float
        Board-frame vector pointing up when the wearer stands (normalised
        here); ``(0, 0, 1)`` for our slipper board, ``(0, -1, 0)`` for the
        SisFall waist device.
    impact_threshold_g : float
        Minimum peak of |a| for an impact, in g.
    soft_impact_threshold_g : float
        Minimum peak of |a|, in g, for a soft fall (needs lying after and a
        change of at least ``soft_change_deg``).
    impact_merge_s : float
        Above-threshold samples closer than this (s) belong to one impact.
    orientation_change_deg : float
        Minimum angle between the gravity direction before and after, in °.
    soft_change_deg : float
        Minimum orientation change for a soft fall, in °.
    upright_max_deg : float
        Largest tilt from ``upright_direction`` before the impact, in °.
    lying_min_deg : float
        Smallest tilt of a ``posture_s`` sub-window that counts as lying, in °.
    lying_fraction : float
        Least share of the after-window's sub-windows that must be lying.
    lying_after_s : float
        Length of the after-posture window (from ``settle_s``), in s.
    posture_s : float
        Length of the sub-windows of the lying test, in s.
    before_s : float
        Length of the before-window, in s; its most upright ``posture_s``
        sub-window is the posture before.
    gap_before_s : float
        Gap between the end of the before-window and the impact, in s (skips
        the descent).
    settle_s : float
        Time from the impact to the start of the stillness and posture
        windows, in s.
    still_after_s : float
        Length of the stillness window, in s.
    still_threshold_g : float
        Maximum activity (root of summed per-axis variances) when still, in g.
    min_after_s : float
        Least post-impact data, in s, to judge a recording that ends early.
    min_settle_s : float
        Earliest start of a shortened after-window after the impact, in s.
    min_before_s : float
        Least data before the impact, in s, for the before-posture.

    Attributes
    ----------
    falls_ : list of FallEvent
        After :meth:`detect`: one :class:`~carewatch.signal.results.FallEvent`
        per fall, ``t_s`` in s from the first sample.
    n_candidates_ : int
        Number of impacts examined (peaks above the lower of the two impact
        thresholds).
    """

    def __init__(
        self,
        *,
        upright_direction=(0.0, 0.0, 1.0),
        impact_threshold_g: float = 2.0,
        soft_impact_threshold_g: float = 1.5,
        impact_merge_s: float = 0.25,
        orientation_change_deg: float = 45.0,
        soft_change_deg: float = 60.0,
        upright_max_deg: float = 60.0,
        lying_min_deg: float = 60.0,
        lying_fraction: float = 0.8,
        lying_after_s: float = 4.0,
        posture_s: float = 1.0,
        before_s: float = 1.5,
        gap_before_s: float = 1.0,
        settle_s: float = 1.0,
        still_after_s: float = 2.0,
        still_threshold_g: float = 0.1,
        min_after_s: float = 0.5,
        min_settle_s: float = 0.3,
        min_before_s: float = 0.25,
    ) -> None:
        up = np.asarray(upright_direction, dtype=np.float64)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or not np.linalg.norm(up) > 0:
            raise ValueError(f"upright_direction must be a non-zero 3-vector, got {upright_direction!r}")
        self.upright_direction = tuple(float(v) for v in up / np.linalg.norm(up))
        self.impact_threshold_g = impact_threshold_g
        self.soft_impact_threshold_g = soft_impact_threshold_g
        self.impact_merge_s = impact_merge_s
        self.orientation_change_deg = orientation_change_deg
        self.soft_change_deg = soft_change_deg
        self.upright_max_deg = upright_max_deg
        self.lying_min_deg = lying_min_deg
        self.lying_fraction = lying_fraction
        self.lying_after_s = lying_after_s
        self.posture_s = posture_s
        self.before_s = before_s
        self.gap_before_s = gap_before_s
        self.settle_s = settle_s
        self.still_after_s = still_after_s
        self.still_threshold_g = still_threshold_g
        self.min_after_s = min_after_s
        self.min_settle_s = min_settle_s
        self.min_before_s = min_before_s

    def detect(self, acc_mps2: np.ndarray, sampling_hz: float) -> FallDetector:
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
            ``self``, with ``falls_`` and ``n_candidates_`` set.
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
        self.falls_: list[FallEvent] = []
        if len(peaks) == 0:
            return self
        stats = _BlockStats(acc, mag2, max(1, int(round(BLOCK_S * fs))))
        f = self._features(stats, fs, peaks)
        upright = f["valid"] & (f["tilt_before"] <= self.upright_max_deg)
        lying = f["lying_fraction"] >= self.lying_fraction
        still = f["activity_g"] <= self.still_threshold_g
        turned = f["angle"] >= self.orientation_change_deg
        hard = upright & turned & (peak_g >= self.impact_threshold_g)
        soft = (
            upright
            & lying
            & (peak_g >= self.soft_impact_threshold_g)
            & (f["angle"] >= max(self.orientation_change_deg, self.soft_change_deg))
        )
        rule = np.where(hard & lying, 0, np.where(hard & still, 1, np.where(soft, 2, -1)))
        aftermath = int(round((self.settle_s + max(self.still_after_s, self.lying_after_s)) * fs))
        qualifying = np.flatnonzero(rule >= 0)
        busy_until = -1
        for first in qualifying:
            if peaks[first] <= busy_until:
                continue  # a later impact of a fall already reported
            busy_until = peaks[first] + aftermath
            # One fall, one event: of the qualifying impacts within its
            # aftermath (a bump during the descent, the landing, bounces),
            # report the strongest -- the landing.
            group = qualifying[(peaks[qualifying] >= peaks[first]) & (peaks[qualifying] <= busy_until)]
            k = group[np.argmax(peak_g[group])]
            self.falls_.append(
                FallEvent(
                    t_s=float(peaks[k] / fs),
                    peak_g=float(peak_g[k]),
                    rule=RULES[rule[k]],
                    orientation_change_deg=float(f["angle"][k]),
                    tilt_before_deg=float(f["tilt_before"][k]),
                    tilt_after_deg=float(f["tilt_after"][k]),
                    lying_fraction=float(f["lying_fraction"][k]),
                    still_after_s=float(f["after_s"][k]),
                    activity_after_g=float(f["activity_g"][k]),
                )
            )
        return self

    def _impacts(self, mag2: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
        """Group above-threshold samples of ``mag2`` (|a|², m²/s⁴) into impacts.

        The threshold is the lower of the two impact thresholds.

        Returns
        -------
        peaks : numpy.ndarray of int
            Sample index of each impact's (first) largest |a|.
        peak_g : numpy.ndarray of float
            That peak's |a| in g.
        """
        threshold_g = min(self.impact_threshold_g, self.soft_impact_threshold_g)
        limit = (threshold_g * STANDARD_GRAVITY_MPS2) ** 2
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

    def _after_window(self, n: int, fs: float, peaks: np.ndarray, length_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sample range ``[start, stop)`` of an after-window of ``length_s``.

        The window starts ``settle_s`` after the impact; near the end of the
        data it ends at the last sample and, if shorter than ``min_after_s``,
        is moved back (not before ``min_settle_s`` after the impact).
        """
        need = _samples(self.min_after_s, fs)
        start = peaks + _samples(self.settle_s, fs)
        stop = np.minimum(n, start + _samples(length_s, fs))
        short = stop - start < need
        start = np.where(short, np.maximum(peaks + _samples(self.min_settle_s, fs), n - need), start)
        return start, np.where(short, n, stop)

    def _features(self, stats: _BlockStats, fs: float, peaks: np.ndarray) -> dict:
        """Posture and post-impact activity of every impact (vectorised).

        Windows are snapped outwards to blocks of ``BLOCK_S`` seconds.  An
        impact without enough data before or after is not ``valid``.

        Returns
        -------
        dict of numpy.ndarray
            ``valid``, ``angle`` (orientation change, °), ``tilt_before`` and
            ``tilt_after`` (°), ``lying_fraction``, ``activity_g`` (g) and
            ``after_s`` (s of stillness window observed).
        """
        n = stats.n_samples
        need = _samples(self.min_after_s, fs)
        s_start, s_stop = self._after_window(n, fs, peaks, self.still_after_s)
        p_start, p_stop = self._after_window(n, fs, peaks, self.lying_after_s)
        b_stop = peaks - _samples(self.gap_before_s, fs)
        b_start = np.maximum(0, b_stop - _samples(self.before_s, fs))
        valid = (
            (s_stop - s_start >= need)
            & (p_stop - p_start >= need)
            & (b_stop - b_start >= _samples(self.min_before_s, fs))
        )
        ranges = []
        for start, stop in ((s_start, s_stop), (p_start, p_stop), (b_start, b_stop)):
            lo, hi = stats.block_range(start, stop)
            valid &= hi > lo
            ranges.append((lo, hi))
        ranges = [(np.where(valid, lo, 0), np.where(valid, hi, 1)) for lo, hi in ranges]
        (s_lo, s_hi), (p_lo, p_hi), (b_lo, b_hi) = ranges
        _, still_var, still_n = stats.window(s_lo, s_hi)
        after_mean, _, _ = stats.window(p_lo, p_hi)
        up = np.asarray(self.upright_direction)
        sub = max(1, int(round(self.posture_s * fs / stats.block)))
        cos = stats.sub_cos(sub, up)
        before_mean = stats.most_upright(cos, sub, b_lo, b_hi)
        tilt_before = _angles_deg(before_mean, up[None, :])
        tilt_after = _angles_deg(after_mean, up[None, :])
        fraction = stats.lying_fraction(cos, sub, p_lo, p_hi, up, self.lying_min_deg)
        return {
            "valid": valid,
            "angle": np.where(valid, _angles_deg(before_mean, after_mean), 0.0),
            "tilt_before": np.where(valid, tilt_before, 180.0),
            "tilt_after": np.where(valid, tilt_after, 0.0),
            "lying_fraction": np.where(valid, fraction, 0.0),
            "activity_g": np.sqrt(np.maximum(still_var, 0.0)) / STANDARD_GRAVITY_MPS2,
            "after_s": still_n / fs,
        }


BLOCK_S = 0.05
"""Resolution (s) of the window statistics."""


def _samples(seconds: float, fs: float) -> int:
    """``seconds`` as a whole number of samples at ``fs``."""
    return int(round(seconds * fs))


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
        starts = np.arange(0, n, block)
        if n:
            sums, squares = np.add.reduceat(acc, starts, axis=0), np.add.reduceat(mag2, starts)
        else:
            sums, squares = np.zeros((0, 3)), np.zeros(0)
        counts = np.minimum(starts + block, n) - starts
        self.sum = np.concatenate([np.zeros((1, 3)), np.cumsum(sums, axis=0)])
        self.square = np.concatenate([[0.0], np.cumsum(squares)])
        self.count = np.concatenate([[0], np.cumsum(counts)])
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

    def sub_cos(self, sub: int, up: np.ndarray) -> np.ndarray:
        """Cosine of the tilt from unit vector ``up`` of every ``sub``-block
        sub-window, indexed by its first block (empty when the signal is
        shorter than ``sub`` blocks; 1 for a zero mean)."""
        d = self.sum[sub:] - self.sum[:-sub] if len(self.sum) > sub else np.zeros((0, 3))
        dot = d @ up
        norm = np.sqrt(np.einsum("ij,ij->i", d, d))
        return np.where(norm > 0, dot / np.where(norm > 0, norm, 1.0), 1.0)

    def lying_fraction(
        self, cos: np.ndarray, sub: int, lo: np.ndarray, hi: np.ndarray, up: np.ndarray, lying_min_deg: float
    ) -> np.ndarray:
        """Share of the ``sub``-block sub-windows inside blocks ``[lo, hi)``
        tilted at least ``lying_min_deg`` (``cos`` from :meth:`sub_cos`).

        A window shorter than ``sub`` blocks is judged by its own mean (0 or 1).
        """
        fits = hi - lo >= sub
        cum = np.concatenate([[0], np.cumsum(cos <= np.cos(np.radians(lying_min_deg)))])
        last = np.where(fits, hi - sub, lo)  # last sub-window start, inclusive
        fraction = (cum[np.where(fits, last + 1, 0)] - cum[np.where(fits, lo, 0)]) / (last + 1 - lo)
        mean, _, _ = self.window(lo, hi)
        return np.where(fits, fraction, (_angles_deg(mean, up[None, :]) >= lying_min_deg) * 1.0)

    def most_upright(self, cos: np.ndarray, sub: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Mean vector of the least tilted ``sub``-block sub-window inside blocks
        ``[lo, hi)`` (``cos`` from :meth:`sub_cos`; the whole window's mean
        when it is shorter), ``(k, 3)``."""
        fits = hi - lo >= sub
        mean, _, _ = self.window(lo, hi)
        if not fits.any():
            return mean
        last = np.where(fits, hi - sub, lo)
        offsets = np.arange(int((last - lo).max()) + 1)
        index = lo[:, None] + offsets[None, :]
        inside = index <= last[:, None]
        candidates = np.where(inside, cos[np.minimum(index, len(cos) - 1)], -np.inf)
        best = lo + np.argmax(candidates, axis=1)
        best_mean, _, _ = self.window(best, best + sub)
        return np.where(fits[:, None], best_mean, mean)


def _angles_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise angle between ``(k, 3)`` vectors (``v`` may be ``(1, 3)``),
    in degrees (0 for zero vectors)."""
    v = np.broadcast_to(v, u.shape)
    norm = np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)
    cos = np.einsum("ij,ij->i", u, v) / np.where(norm > 0, norm, 1.0)
    return np.where(norm > 0, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))), 0.0)


def detect_falls(acc_mps2: np.ndarray, sampling_hz: float, **params) -> list[FallEvent]:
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
    list of FallEvent
        The detector's ``falls_``.
    """
    return FallDetector(**params).detect(acc_mps2, sampling_hz).falls_


def gated_fall_events(
    detector: FallDetector,
    work_fused_mps2: np.ndarray,
    factor: int,
    fs: float,
    *,
    n_samples: int,
    full_rate: Callable[[int, int], np.ndarray],
    t0_s: float,
    prefilter_g: float = FALL_PREFILTER_G,
    context_s: float = FALL_CONTEXT_S,
) -> list[FallEvent]:
    """Falls of one stretch, the detector run at the full rate only around possible impacts.

    An impact lifts the work-rate magnitude (``work_fused_mps2``, groups of
    ``factor`` samples averaged) above ``prefilter_g``; the detector then
    sees ``context_s`` on either side of each such moment, read with
    ``full_rate(start, stop)`` (the fused acceleration of samples
    ``[start, stop)`` of the stretch, m/s²).  Quiet time, most of a day, is
    never converted at the full rate.  Event times are ``t0_s`` plus the
    offset in the stretch, s.
    """
    magnitude_g = np.linalg.norm(work_fused_mps2, axis=1) / STANDARD_GRAVITY_MPS2
    hot = np.flatnonzero(magnitude_g > prefilter_g) * factor
    if len(hot) == 0:
        return []
    context = int(context_s * fs)
    windows = np.column_stack([np.maximum(hot - context, 0), np.minimum(hot + factor + context, n_samples)])
    merged = [list(windows[0])]
    for start, stop in windows[1:]:
        if start <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], stop)
        else:
            merged.append([start, stop])
    events = []
    for start, stop in merged:
        for event in detector.clone().detect(full_rate(start, stop), fs).falls_:
            events.append(replace(event, t_s=float(t0_s + start / fs + event.t_s)))
    return events
