"""Stage 3: stillness.

Two separate questions are answered here:

* *constant velocity* (translation): the averaged specific force hardly
  varies.  An accelerometer cannot tell standing still from walking at a
  perfectly steady speed, so these runs are only *candidates*; the baseline
  stage later decides which candidates are at rest and which are cruising.
* *no rotation*: the two sensors agree (no tangential term ``alpha*d`` and no
  centripetal term ``-omega**2*d``).  A person turning on the spot has constant
  translation but is not still.
"""

from __future__ import annotations

import numpy as np

from carewatch.signal.algorithm import Algorithm
from carewatch.signal.windows import drop_short_runs, mask_from_runs, moving_mean, moving_std, runs, window_samples


def _adaptive_threshold(statistic: np.ndarray, factor: float, floor: float, ceiling: float) -> float:
    """``factor`` times the recording's own noise floor, bounded to a sane range."""
    noise_floor = float(np.percentile(statistic, 5)) if len(statistic) else floor
    return float(np.clip(factor * noise_floor, floor, ceiling))


class StillnessDetector(Algorithm):
    """Find constant-velocity candidates and rotation-free samples.

    Parameters
    ----------
    window_s : float
        Length of the centred moving window, s.  Half a second is long enough
        to average sensor noise and shorter than a step.
    min_still_s : float
        Shortest candidate run kept, s.
    noise_factor : float
        Threshold as a multiple of the recording's noise floor (5th percentile
        of the moving standard deviation).
    acc_std_min_mps2, acc_std_max_mps2 : float
        Bounds of the translation threshold, m/s².
    rot_std_min_mps2, rot_std_max_mps2 : float
        Bounds of the threshold on the moving standard deviation of the
        sensor difference, m/s².
    centripetal_mps2 : float
        Largest sustained ``|a1x - a2x|`` (beyond its resting value) still
        counted as no rotation, m/s²; 0.05 m/s² is ω ≈ 0.7 rad/s at d = 0.1 m.
    gyro_still_radps : float
        With a gyroscope: the largest moving-average angular rate (beyond
        its median, the offset) counted as no rotation, rad/s.  A standing
        person sways at 0.01-0.05 rad/s; a walking trunk turns at 0.3-1
        rad/s and a slow turn on the spot at more than 0.3 rad/s.

    Attributes
    ----------
    constant_velocity_ : ndarray of bool, shape (n,)
        Samples in runs of nearly constant velocity (candidates for rests).
    no_rotation_ : ndarray of bool, shape (n,)
        Samples where the sensor difference shows no rotation (all True for one sensor).
    acc_threshold_mps2_, rot_threshold_mps2_ : float
        The adaptive thresholds used, m/s² (the rotation one NaN without a sensor difference).
    """

    def __init__(
        self,
        *,
        window_s: float = 0.5,
        min_still_s: float = 0.6,
        noise_factor: float = 3.0,
        acc_std_min_mps2: float = 0.04,
        acc_std_max_mps2: float = 0.15,
        rot_std_min_mps2: float = 0.06,
        rot_std_max_mps2: float = 0.25,
        centripetal_mps2: float = 0.05,
        gyro_still_radps: float = 0.1,
    ) -> None:
        self.window_s = window_s
        self.min_still_s = min_still_s
        self.noise_factor = noise_factor
        self.acc_std_min_mps2 = acc_std_min_mps2
        self.acc_std_max_mps2 = acc_std_max_mps2
        self.rot_std_min_mps2 = rot_std_min_mps2
        self.rot_std_max_mps2 = rot_std_max_mps2
        self.centripetal_mps2 = centripetal_mps2
        self.gyro_still_radps = gyro_still_radps

    def detect(
        self,
        acc_mps2: np.ndarray,
        sampling_hz: float,
        diff_mps2: np.ndarray | None = None,
        gyro_radps: np.ndarray | None = None,
    ) -> StillnessDetector:
        """Classify every sample.

        Parameters
        ----------
        acc_mps2 : ndarray, shape (n, 3)
            Averaged specific force of the board, m/s².
        sampling_hz : float
        diff_mps2 : ndarray, shape (n, 3), optional
            Sensor difference a1 - a2 (misalignment compensated), m/s².
        gyro_radps : ndarray, shape (n, 3), optional
            Angular rate (IMU board), rad/s; it, not the sensor difference,
            then tells rotation.

        Sets ``constant_velocity_`` (bool, n), ``no_rotation_`` (bool, n; all
        True with neither a second sensor nor a gyroscope), ``acc_threshold_mps2_``,
        ``rot_threshold_mps2_``.
        """
        size = window_samples(self.window_s, sampling_hz)
        acc_spread = np.sqrt((moving_std(acc_mps2, size) ** 2).sum(axis=1))
        self.acc_threshold_mps2_ = _adaptive_threshold(
            acc_spread, self.noise_factor, self.acc_std_min_mps2, self.acc_std_max_mps2
        )
        candidate = acc_spread < self.acc_threshold_mps2_
        min_samples = int(round(self.min_still_s * sampling_hz))
        # A rest that the recording's first or last sample cuts short is
        # still a rest: its edge is not blurred by the window.
        self.constant_velocity_ = drop_short_runs(candidate, min_samples) | _end_runs(candidate, size)

        if gyro_radps is not None:
            self.rot_threshold_mps2_ = float("nan")
            quiet = gyro_radps[self.constant_velocity_] if self.constant_velocity_.sum() > size else gyro_radps
            rate = moving_mean(gyro_radps - np.median(quiet, axis=0), size)
            self.no_rotation_ = drop_short_runs(np.linalg.norm(rate, axis=1) < self.gyro_still_radps, min_samples)
            return self
        if diff_mps2 is None:
            self.no_rotation_ = np.ones(len(acc_mps2), dtype=bool)
            self.rot_threshold_mps2_ = float("nan")
            return self
        planar = diff_mps2[:, :2]
        rot_spread = np.sqrt((moving_std(planar, size) ** 2).sum(axis=1))
        self.rot_threshold_mps2_ = _adaptive_threshold(
            rot_spread, self.noise_factor, self.rot_std_min_mps2, self.rot_std_max_mps2
        )
        resting = self.constant_velocity_ & (rot_spread < self.rot_threshold_mps2_)
        reference_x = float(np.median(planar[resting, 0])) if resting.any() else float(np.median(planar[:, 0]))
        centripetal = np.abs(moving_mean(planar[:, 0], size) - reference_x)
        no_rotation = (rot_spread < self.rot_threshold_mps2_) & (centripetal < self.centripetal_mps2)
        self.no_rotation_ = drop_short_runs(no_rotation, min_samples)
        return self


def _end_runs(mask: np.ndarray, min_samples: int) -> np.ndarray:
    """The True runs of ``mask`` touching its first or last sample that are at least ``min_samples`` long."""
    bounds = runs(mask)
    ends = bounds[((bounds[:, 0] == 0) | (bounds[:, 1] == len(mask))) & (bounds[:, 1] - bounds[:, 0] >= min_samples)]
    return mask_from_runs(ends, len(mask))
