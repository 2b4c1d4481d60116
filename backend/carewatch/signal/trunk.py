"""Walking-trunk corrections of the body mount (a board in clothing or on a belt).

A trunk is not the rigid, level board of the paper: it leans and sways at
every step, and a belt board sits behind the axis the body turns about.
Two corrections follow from the physics of walking:

* :class:`SteadyWalkBias`: in steady walking the speed repeats stride after
  stride, so the forward acceleration averages to zero over strides; what
  its mean shows there is a tilt error (1° reads 0.17 m/s²), not speed.
  Speed itself is known only from the starts and stops next to rests, so
  the velocity error the rests reveal is put there, not spread over the walk.
* :func:`stepping` and :func:`stops_after_steps`: nobody glides.  A walker's
  speed is kept up step by step (the trunk surges forward at every step,
  1.5-2.2 steps/s), so a constant-velocity part right next to steps is a
  stop, not a cruise: a cruise without steps exists only where no steps are
  seen at all (a wheelchair, a simulated walk without gait).
* :class:`StepSpeed`: the walking speed from the trunk's rise and fall at
  every step (an inverted pendulum over the stance leg, Zijlstra & Hof
  2003), which does not drift: integrating the forward acceleration sets
  the speed of a whole walk by its start and stop, and a 0.5 m/s error
  there holds until the next rest.
* :func:`lever_arm_force`: with a gyroscope, the reading of a board that
  turns about an axis it is not on (``alpha × r + w × (w × r)``: 0.6 m/s²
  for 15 cm at a U-turn's 2 rad/s) is removed before integration.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation
from scipy.signal import butter, find_peaks, sosfiltfilt

from carewatch.signal.algorithm import Algorithm
from carewatch.signal.windows import drop_short_runs, mask_from_runs, moving_mean, window_samples
from carewatch.signal.zupt import skew_matrices


class SteadyWalkBias(Algorithm):
    """Remove the forward-acceleration mean of steady walking; say where velocity error accrues.

    Parameters
    ----------
    settle_s : float
        Walking this long after a rest ends (or before the next begins) is
        a start or a stop, not steady: gait initiation and termination take
        2-3 steps (1.5 s at 1.8 steps/s) after a weight shift of up to 1.5 s.
    window_s : float
        Averaging window of the steady mean: about four strides.
    steady_clock : float
        The rate at which velocity error accrues in steady walking relative
        to starts and stops (the clock of the rest-to-rest baseline).

    Attributes
    ----------
    forward_mps2_ : ndarray, shape (n,)
        The forward acceleration less the tilt error, m/s².
    clock_ : ndarray, shape (n,) or None
        Non-decreasing time in which the velocity baseline is linear (None:
        no steady walking, the sample index).
    steady_ : ndarray of bool, shape (n,)
    """

    def __init__(self, *, settle_s: float = 3.5, window_s: float = 4.0, steady_clock: float = 0.02) -> None:
        self.settle_s = settle_s
        self.window_s = window_s
        self.steady_clock = steady_clock

    def estimate(self, forward_mps2: np.ndarray, rest_candidates: np.ndarray, sampling_hz: float) -> SteadyWalkBias:
        """Set ``forward_mps2_``, ``clock_`` and ``steady_``.

        Parameters
        ----------
        forward_mps2 : ndarray, shape (n,)
            Horizontal acceleration along the walking direction, m/s².
        rest_candidates : ndarray, shape (r, 2)
            Constant-velocity runs (rests and cruises), sample indices.
        sampling_hz : float
        """
        n = len(forward_mps2)
        candidate = mask_from_runs(rest_candidates, n)
        self.steady_ = ~binary_dilation(candidate, iterations=max(1, int(self.settle_s * sampling_hz)))
        if not self.steady_.any() or not candidate.any():
            self.forward_mps2_, self.clock_ = forward_mps2, None
            return self
        size = window_samples(self.window_s, sampling_hz)
        share = moving_mean(self.steady_.astype(float), size)
        mean = moving_mean(np.where(self.steady_, forward_mps2, 0.0), size) / np.maximum(share, 1e-9)
        knots = np.flatnonzero(self.steady_ | candidate)
        bias = np.interp(np.arange(n), knots, np.where(self.steady_, mean, 0.0)[knots])
        self.forward_mps2_ = forward_mps2 - bias
        self.clock_ = np.cumsum(np.where(self.steady_, self.steady_clock, 1.0))
        return self


def stepping(
    linear_mps2: np.ndarray,
    sampling_hz: float,
    *,
    threshold_mps2: float = 0.3,
    step_period_s: float = 0.5,
    window_s: float = 1.0,
    min_series_s: float = 2.5,
) -> np.ndarray:
    """Where the trunk shows steps: acceleration at step rate above ``threshold_mps2``, in series.

    The high-pass (less a moving mean over ``step_period_s``) keeps the
    surge of each step (1.5-2.2 Hz; a 1 cm surge at 1.8 Hz is 1.3 m/s²) and
    drops the smooth acceleration of starts, stops and curves (a 1 s ramp
    keeps a tenth of its amplitude); the RMS over ``window_s`` of what is
    left exceeds standing sway (0.05-0.1 m/s²) and sensor noise severalfold.
    Steps come in series: a single jolt (an abrupt start or stop, a bump)
    is not gait, so only runs of at least ``min_series_s`` (four steps) count.

    Parameters
    ----------
    linear_mps2 : ndarray, shape (n, k)
        Acceleration less gravity (all of it, or its horizontal part: the
        surge is horizontal), m/s².
    sampling_hz : float
    threshold_mps2 : float
    step_period_s : float
    window_s : float
    min_series_s : float

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    fast = linear_mps2 - moving_mean(linear_mps2, window_samples(step_period_s, sampling_hz))
    power = moving_mean((fast**2).sum(axis=1), window_samples(window_s, sampling_hz))
    return drop_short_runs(np.sqrt(np.maximum(power, 0.0)) > threshold_mps2, int(round(min_series_s * sampling_hz)))


def stops_after_steps(
    candidate_runs: np.ndarray, steps: np.ndarray, sampling_hz: float, *, gap_s: float = 1.0
) -> np.ndarray:
    """Per candidate run: whether steps come within ``gap_s`` before its start or after its end.

    Parameters
    ----------
    candidate_runs : ndarray, shape (r, 2)
        Constant-velocity runs, sample indices.
    steps : ndarray of bool, shape (n,)
        :func:`stepping`.
    sampling_hz : float
    gap_s : float
        The blur of the constant-velocity window's edge and of the last step, s.

    Returns
    -------
    ndarray of bool, shape (r,)
    """
    if len(candidate_runs) == 0:
        return np.zeros(0, dtype=bool)
    gap = max(1, int(round(gap_s * sampling_hz)))
    count = np.concatenate(([0], np.cumsum(steps)))
    n = len(steps)
    before = count[candidate_runs[:, 0]] - count[np.maximum(candidate_runs[:, 0] - gap, 0)]
    after = count[np.minimum(candidate_runs[:, 1] + gap, n)] - count[candidate_runs[:, 1]]
    return (before > 0) | (after > 0)


class StepSpeed(Algorithm):
    """Walking speed from the vertical excursion of the trunk at each step (inverted pendulum).

    At every step the body vaults over the stance leg: the centre of mass
    rises and falls by ``h``, and the step is ``2 sqrt(2 L h - h²)`` for a
    leg of length ``L``, times ``correction`` for the double-support phase
    and the foot's roll-over that the pendulum leaves out (Zijlstra & Hof,
    Gait & Posture 2003: 1.25).  The vertical position comes from the
    vertical acceleration integrated twice inside a band-pass around the
    step rate; a step runs from one peak of it (mid-stance) to the next.
    Measured on 46 real out-and-back walks (lower back, walk length 20 m):
    median 0.96, all within ±20 %, with the leg length from the walker's
    height or from a default height of 1.70 m alike.

    Parameters
    ----------
    leg_length_m : float
        Hip-joint height, m: 0.53 × body height (anthropometry); the
        default is that of a 1.70 m adult.  The step goes with its square
        root, so 10 % of height error is 5 % of speed.
    correction : float
        Step length over the pendulum's (Zijlstra & Hof's 1.25).
    band_hz : tuple of float
        Band of the trunk's vertical motion at step rate (1.4-2.4 steps/s,
        with room for slow and fast walkers), Hz.
    min_rise_m : float
        A rise smaller than this is not a step (sway, sensor noise), m.
    min_step_s, max_step_s : float
        Step durations people walk with, s.

    Attributes
    ----------
    speed_mps_ : ndarray, shape (n,)
        Step length over step duration through each step, m/s (0 outside steps).
    valid_ : ndarray of bool, shape (n,)
        Samples inside a detected step (not the first or last of a series).
    steps_ : int
        Steps found.
    step_s_ : float
        Median step duration, s (NaN without steps).
    """

    def __init__(
        self,
        *,
        leg_length_m: float = 0.90,
        correction: float = 1.25,
        band_hz: tuple[float, float] = (0.5, 5.0),
        min_rise_m: float = 0.005,
        min_step_s: float = 0.3,
        max_step_s: float = 1.0,
    ) -> None:
        self.leg_length_m = leg_length_m
        self.correction = correction
        self.band_hz = band_hz
        self.min_rise_m = min_rise_m
        self.min_step_s = min_step_s
        self.max_step_s = max_step_s

    def estimate(self, vertical_mps2: np.ndarray, walking: np.ndarray, sampling_hz: float) -> StepSpeed:
        """Set ``speed_mps_``, ``valid_`` and ``steps_``.

        Parameters
        ----------
        vertical_mps2 : ndarray, shape (n,)
            Acceleration along the vertical, gravity removed, m/s².
        walking : ndarray of bool, shape (n,)
            Where steps may be (:func:`stepping`).
        sampling_hz : float
        """
        n = len(vertical_mps2)
        self.speed_mps_ = np.zeros(n)
        self.valid_ = np.zeros(n, dtype=bool)
        self.steps_ = 0
        self.step_s_ = float("nan")
        if n < 4 * sampling_hz or not walking.any():
            return self
        low, high = self.band_hz
        sos = butter(2, [low, min(high, 0.45 * sampling_hz)], btype="band", fs=sampling_hz, output="sos")
        velocity = sosfiltfilt(sos, np.cumsum(sosfiltfilt(sos, vertical_mps2)) / sampling_hz)
        height = sosfiltfilt(sos, np.cumsum(velocity) / sampling_hz)
        peaks, _ = find_peaks(height, distance=max(1, int(self.min_step_s * sampling_hz)), prominence=self.min_rise_m)
        if len(peaks) < 2:
            return self
        a, b = peaks[:-1], peaks[1:]
        duration = (b - a) / sampling_hz
        trough = np.minimum.reduceat(height, peaks)[:-1]  # the lowest point between consecutive peaks
        rise = 0.5 * (height[a] + height[b]) - trough
        length = self.correction * 2.0 * np.sqrt(np.maximum(2.0 * self.leg_length_m * rise - rise**2, 0.0))
        ok = (duration <= self.max_step_s) & (rise >= self.min_rise_m) & walking[a] & walking[b]
        # The first and the last step of a series start and stop the walk: not the pendulum's steady vault.
        series = np.concatenate(([False], ok, [False])).astype(np.int8)
        edges = np.diff(series)
        first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        ok[first] = False
        ok[last] = False
        for start, stop, step_m, step_s in zip(a[ok], b[ok], length[ok], duration[ok], strict=True):
            self.speed_mps_[start:stop] = step_m / step_s
            self.valid_[start:stop] = True
        self.steps_ = int(ok.sum())
        self.step_s_ = float(np.median(duration[ok])) if ok.any() else float("nan")
        return self


def lever_arm_force(
    linear_mps2: np.ndarray, gyro_radps: np.ndarray, sampling_hz: float, *, min_rate_radps: float = 1.0
) -> np.ndarray:
    """The reading of turning about an axis the board is not on, ``alpha × r + w × (w × r)``, m/s².

    The lever ``r`` (board frame, m) is the least-squares fit over fast
    turns (``|w|`` above ``min_rate_radps``), where the lever terms dominate
    the body's own acceleration; on a belt it comes out at 5-20 cm.

    Parameters
    ----------
    linear_mps2 : ndarray, shape (n, 3)
        Specific force less gravity, board frame, m/s².
    gyro_radps : ndarray, shape (n, 3)
        Angular rate, offset removed, board frame, rad/s.
    sampling_hz : float
    min_rate_radps : float

    Returns
    -------
    ndarray, shape (n, 3)
        Zero when there are too few fast turns to fit ``r``.
    """
    fast = np.linalg.norm(gyro_radps, axis=1) > min_rate_radps
    if fast.sum() < 10:
        return np.zeros_like(linear_mps2)
    rate = skew_matrices(gyro_radps)
    design = skew_matrices(np.gradient(gyro_radps, 1.0 / sampling_hz, axis=0)) + rate @ rate
    lever, *_ = np.linalg.lstsq(design[fast].reshape(-1, 3), linear_mps2[fast].reshape(-1), rcond=None)
    return design @ lever
