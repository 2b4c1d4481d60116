"""The foot-mount (slipper) pipeline: stride by stride, at the full sample rate.

A slipper board is a foot: every stride it strikes the floor, rests flat on
it for 0.1–0.4 s (longer in slow, shuffling gait), then pitches by up to
−70°…+25° through the swing.  Integrating such a signal between rests at the
ends of a walk (the body pipeline) fails; a foot instead offers a zero
velocity at every stance.  Stages (see ``docs/pipeline.md``):

1. counts -> m/s² (calibration), misalignment, clipped samples marked missing;
2. stance detection per stride (:class:`~carewatch.signal.stance.StanceDetector`);
3. the foot's angular rate: the gyroscope (IMU board) or, on the paper's
   two-accelerometer board, rebuilt from the sensor difference stride by
   stride (:class:`PairRate`);
4. strapdown navigation with a zero-velocity update at every stance sample
   (:class:`~carewatch.signal.zupt.ZuptKalman`), which re-levels the tilt at
   every stance and carries the heading from stride to stride;
5. rests (stances of at least ``rest_min_s``), bouts, travel patterns and falls.
"""

from __future__ import annotations

import numpy as np

from carewatch.behaviour.falls import FallDetector
from carewatch.signal.calibration import clipped_samples
from carewatch.signal.noise import NoiseAccumulator
from carewatch.signal.pipeline import AnalysisResult, Pipeline, physical_samples, summarise_movement
from carewatch.signal.stance import StanceDetector
from carewatch.signal.types import Calibration, Recording
from carewatch.signal.windows import drop_short_runs, lowpass, runs
from carewatch.signal.zupt import ZuptKalman

FOOT_METHOD = "zupt"


def fill_missing(values: np.ndarray, missing: np.ndarray) -> np.ndarray:
    """Linear interpolation across missing samples (clipped on a rail, lost) along axis 0."""
    if not missing.any() or missing.all():
        return values
    filled = np.array(values, dtype=float, copy=True)
    good = np.flatnonzero(~missing)
    bad = np.flatnonzero(missing)
    for axis in range(filled.shape[1]):
        filled[bad, axis] = np.interp(bad, good, filled[good, axis])
    return filled


def pair_angular_acceleration(difference_mps2: np.ndarray, missing: np.ndarray, fs: float, separation_m: float,
                              lowpass_hz: float = 15.0) -> np.ndarray:
    """What an accelerometer pair along the foot's long axis says of its rotation, rad/s².

    With sensor 1 at ``+d/2`` and sensor 2 at ``−d/2`` on the board's x axis,
    ``a1 − a2 = α × d + ω × (ω × d)``, so ``−Δz/d = α_y − ω_x ω_z`` (the
    **pitch** angular acceleration) and ``Δy/d = α_z + ω_x ω_y`` (the **yaw**
    angular acceleration); :class:`~carewatch.signal.zupt.ZuptKalman`
    integrates them through each swing.  Missing samples (clipped heel
    strikes) are interpolated inside the stride; foot rotation lies below
    ``lowpass_hz``.

    Returns
    -------
    ndarray, shape (n, 3)
        Columns 0 (roll: not observable, zero), ``−Δz/d`` and ``Δy/d``.
    """
    difference = lowpass(fill_missing(difference_mps2, missing), fs, lowpass_hz)
    return np.column_stack([np.zeros(len(difference)), -difference[:, 2], difference[:, 1]]) / separation_m


class FootPipeline:
    """Configure once, then :meth:`run` on recordings of a foot-mounted board.

    Parameters
    ----------
    rest_min_s : float
        Stances at least this long are rests (between bouts), s; a stride's
        stance is shorter even in slow gait.
    stance : StanceDetector, optional
    kalman : ZuptKalman, optional
        The filter for gyroscope boards.
    pair_kalman : ZuptKalman, optional
        The filter for two-accelerometer boards (noisier rate).
    pair_lowpass_hz : float
        Foot rotation lies below this, Hz (the sensor difference is low-passed).
    fall_detector : FallDetector, optional
    noise_sample_s : float
        Seconds of rest used for the noise report.
    keep_signals : bool
        Keep the fused acceleration (for the HTML report).
    """

    method = FOOT_METHOD
    heading = "zupt"

    def __init__(
        self,
        *,
        rest_min_s: float = 1.5,
        stance: StanceDetector | None = None,
        kalman: ZuptKalman | None = None,
        pair_kalman: ZuptKalman | None = None,
        pair_lowpass_hz: float = 15.0,
        fall_detector: FallDetector | None = None,
        noise_sample_s: float = 30.0,
        keep_signals: bool = False,
    ) -> None:
        self.rest_min_s = rest_min_s
        self.stance = stance or StanceDetector()
        self.kalman = kalman or ZuptKalman(smooth=False)
        self.pair_kalman = pair_kalman or ZuptKalman(rate_noise_radps=0.2)
        self.pair_lowpass_hz = pair_lowpass_hz
        self.fall_detector = fall_detector or FallDetector()
        self.noise_sample_s = noise_sample_s
        self.keep_signals = keep_signals

    def run(self, recording: Recording, calibration: Calibration | None = None) -> AnalysisResult:
        """Analyse a whole recording."""
        fs = recording.sampling_hz
        warnings: list[str] = []
        if calibration is None:
            calibration = Calibration.nominal(recording.n_sensors, fs, recording.separation_m)
            if recording.units == "counts":
                warnings.append("no calibration file: nominal offsets and gains (±3 g over 0..1023) used")
        n = len(recording.samples)
        acc = physical_samples(recording, calibration, 0, n)
        missing = clipped_samples(recording.samples) if recording.units == "counts" else np.zeros(n, dtype=bool)
        fused = acc.mean(axis=1)
        separation_m = calibration.separation_m or recording.separation_m
        detector = self.stance.clone()
        if recording.gyro_radps is not None:
            rate = np.asarray(recording.gyro_radps, dtype=float)
            stance = detector.detect(fused, fs, gyro_radps=rate, missing=missing).stance_
            navigation = self.kalman.clone().estimate(fill_missing(fused, missing), rate, stance, fs)
        elif recording.n_sensors == 2 and separation_m:
            difference = acc[:, 0] - acc[:, 1]
            first = detector.detect(fused, fs, missing=missing).stance_
            if first.any():
                difference = difference - np.median(difference[first], axis=0)
            stance = detector.detect(fused, fs, difference_mps2=difference, missing=missing).stance_
            angular_acc = pair_angular_acceleration(difference, missing, fs, separation_m, self.pair_lowpass_hz)
            navigation = self.pair_kalman.clone().estimate(fill_missing(fused, missing), None, stance, fs,
                                                            angular_acc_radps2=angular_acc)
        else:
            warnings.append("no angular rate (one accelerometer, or unknown separation): the foot's tilt in the "
                            "swing is not tracked and distances are rough")
            stance = detector.detect(fused, fs, missing=missing).stance_
            navigation = self.pair_kalman.clone().estimate(fill_missing(fused, missing), np.zeros((n, 3)), stance, fs)
        velocity = navigation.velocity_mps_
        speed = np.hypot(velocity[:, 0], velocity[:, 1])
        still = drop_short_runs(stance, int(round(self.rest_min_s * fs)))
        t0 = float(recording.t[0]) if len(recording.t) else 0.0
        x, y = navigation.position_m_[:, 0], navigation.position_m_[:, 1]
        bouts, pattern = summarise_movement(still, speed, x, y, fs, t0)
        noise = NoiseAccumulator(recording.n_sensors)
        budget = int(self.noise_sample_s * fs)
        for start, stop in runs(still):
            if budget <= 0:
                break
            stop = min(stop, start + budget)
            budget -= stop - start
            noise.add(acc[start:stop], np.array([[0, stop - start]]))
        falls = Pipeline(fall_detector=self.fall_detector, work_hz=None)
        events = falls.fall_events(recording, calibration, 0, n, fused, 1, t0)
        return AnalysisResult(
            sampling_hz=fs,
            n_samples=n,
            work_factor=1,
            method=self.method,
            heading_method=self.heading,
            calibration_source=calibration.source,
            t0_s=t0,
            work_speed=speed.astype(np.float32),
            work_x=x.astype(np.float32),
            work_y=y.astype(np.float32),
            work_heading=navigation.heading_rad_.astype(np.float32),
            work_still=still,
            clipped=missing,
            bouts=bouts,
            events=events,
            pattern=pattern,
            noise=noise.report(),
            warnings=warnings,
            work_fused_acc_mps2=fused.astype(np.float32) if self.keep_signals else None,
            mount="foot",
            stance=stance,
        )
