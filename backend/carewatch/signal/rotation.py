"""Stage 5: yaw rate and heading.

Two estimators:

* ``beta`` (the paper, section 5): angular acceleration from the sensor
  difference, ``beta = (a1y - a2y) / d``, low-pass filtered and integrated,
  with the yaw rate forced to zero where the board does not rotate.
* ``fused`` (CareWatch): people walk in the direction they face, so while
  walking at speed ``s`` the lateral acceleration in the yawing frame is
  ``omega * s``; that gives the yaw rate without integration.  A turn on the
  spot is bridged by the integrated ``beta`` (drift matched to the known
  rates at both ends) and, where the turn is fast, by the centripetal term
  ``a1x - a2x = -omega**2 * d``.
"""

from __future__ import annotations

import numpy as np

from carewatch.signal.algorithm import Algorithm
from carewatch.signal.baseline import baseline_from_zero_runs, integrate
from carewatch.signal.windows import lowpass, moving_mean, runs, window_samples


def angular_acceleration(diff_mps2: np.ndarray, up: np.ndarray, separation_m: float) -> np.ndarray:
    """Yaw acceleration about the vertical, rad/s².

    A turn about the vertical ``u`` at ``beta`` moves the sensor at ``+d/2``
    along ``u × x`` relative to the one at ``-d/2``, so ``beta`` is the
    difference's component along ``u × x = (0, u_z, -u_y)`` over
    ``d |u × x|²``: ``(a1y - a2y) / d`` on a flat board, and the same
    formula on a board worn upright on a belt (``u`` near its y axis),
    where a roll of the trunk moves the sensors along ``u`` instead and
    drops out.
    """
    tangential = up[:, 2] * diff_mps2[:, 1] - up[:, 1] * diff_mps2[:, 2]
    return tangential / (separation_m * np.clip(1.0 - up[:, 0] ** 2, 0.3, None))


def centripetal_rate_squared(diff_mps2: np.ndarray, up: np.ndarray, separation_m: float) -> np.ndarray:
    """``omega**2`` from ``a1x - a2x = -omega**2 * d * (1 - up_x**2)``, (rad/s)²."""
    return -diff_mps2[:, 0] / (separation_m * np.clip(1.0 - up[:, 0] ** 2, 0.3, None))


def yaw_rate_beta(
    beta_radps2: np.ndarray,
    no_rotation: np.ndarray,
    sampling_hz: float,
    lowpass_hz: float = 2.0,
) -> np.ndarray:
    """The paper's yaw rate: filtered ``beta`` integrated, zero where not rotating."""
    omega_raw = integrate(lowpass(beta_radps2, sampling_hz, lowpass_hz), sampling_hz)
    return omega_raw - baseline_from_zero_runs(omega_raw, runs(no_rotation))


def _smoothed_drift(omega_raw: np.ndarray, known: np.ndarray, known_rate: np.ndarray, size: int) -> np.ndarray:
    """Drift of ``omega_raw`` against the known rates: their difference averaged over ``size`` known samples.

    The walking constraint is right only in the mean over strides (a trunk
    sways sideways once per stride, which reads as ``a_lat / s`` of about
    1 rad/s); the integrated beta is right at every instant up to a slowly
    varying offset.  Averaging their difference over a few strides keeps the
    slow part of the one and the fast part of the other (a complementary
    filter); between known samples the drift is interpolated linearly.
    """
    index = np.flatnonzero(known)
    weight = known.astype(float)
    difference = np.where(known, omega_raw - known_rate, 0.0)
    mean = moving_mean(difference, size)[index] / np.maximum(moving_mean(weight, size)[index], 1e-12)
    return np.interp(np.arange(len(omega_raw)), index, mean)


def _bridge(omega_raw: np.ndarray, known: np.ndarray, known_rate: np.ndarray) -> np.ndarray:
    """Known rates where known; elsewhere ``omega_raw`` with its drift matched at both ends."""
    index = np.flatnonzero(known)
    if len(index) == 0:
        return omega_raw - omega_raw.mean()
    drift = np.interp(np.arange(len(omega_raw)), index, omega_raw[index] - known_rate[index])
    return np.where(known, known_rate, omega_raw - drift)


class FusedYawRate(Algorithm):
    """Yaw rate from walking direction, rotation-free parts, beta and centripetal.

    Parameters
    ----------
    min_speed_mps : float
        Walking speed above which ``omega = a_lateral / speed`` is trusted, m/s.
    lateral_lowpass_hz : float
        Low-pass of lateral acceleration and speed before the division; keeps
        turns (< 0.5 Hz) and removes step sway, Hz.
    beta_lowpass_hz : float
        Low-pass of the angular acceleration, Hz.  Turns on the spot last
        about a second; the bridge removes the drift, so the filter need only
        suppress noise above the turn band.
    use_centripetal : bool
        Also use ``|omega|`` from the centripetal term during fast turns.
        Off by default: at the 20 Hz work rate the group-averaged
        ``omega**2`` is biased during fast turns, and in the benchmark it
        made shapes worse (see docs/pipeline.md).
    min_centripetal_radps : float
        The centripetal term is used where ``|omega|`` exceeds this, rad/s.
    centripetal_window_s : float
        Averaging window of the centripetal term, s; short, because a turn
        on the spot lasts about a second.
    drift_window_s : float or None
        The drift of the integrated beta is the mean of its difference from
        the known rates over this window (2-4 strides: the walking
        constraint is right only in the mean over strides), and beta gives
        the rate everywhere else, walking included.  None: the known rates
        are used where known and beta only bridges the gaps, its drift
        matched at their two ends (a single sample each side, which a
        trunk's sideways sway makes wrong by up to 1 rad/s).  Default None:
        3 s halves the whole-walk shape error on the independent simulator's
        walks with sway but makes a random walk of the project's simulator
        worse (0.04 to 0.28, docs/benchmarks.md), so it is not the default yet.

    Attributes
    ----------
    omega_radps_ : ndarray, shape (n,)
        Yaw rate, rad/s.
    walking_ : ndarray of bool, shape (n,)
        Samples where the walking constraint (lateral acceleration over speed) was used.
    """

    def __init__(
        self,
        *,
        min_speed_mps: float = 0.3,
        lateral_lowpass_hz: float = 3.0,
        beta_lowpass_hz: float = 4.0,
        use_centripetal: bool = False,
        min_centripetal_radps: float = 1.5,
        centripetal_window_s: float = 0.1,
        drift_window_s: float | None = None,
    ) -> None:
        self.drift_window_s = drift_window_s
        self.min_speed_mps = min_speed_mps
        self.lateral_lowpass_hz = lateral_lowpass_hz
        self.beta_lowpass_hz = beta_lowpass_hz
        self.use_centripetal = use_centripetal
        self.min_centripetal_radps = min_centripetal_radps
        self.centripetal_window_s = centripetal_window_s

    def estimate(
        self,
        lateral_mps2: np.ndarray,
        forward_speed_mps: np.ndarray,
        no_rotation: np.ndarray,
        sampling_hz: float,
        beta_radps2: np.ndarray | None = None,
        omega_squared: np.ndarray | None = None,
    ) -> FusedYawRate:
        """Set ``omega_radps_`` (n,) and ``walking_`` (bool mask where the walking constraint was used).

        Parameters
        ----------
        lateral_mps2 : ndarray, shape (n,)
            Horizontal acceleration perpendicular to the walking direction, m/s².
        forward_speed_mps : ndarray, shape (n,)
            Signed speed along the walking direction (baseline removed), m/s.
        no_rotation : ndarray of bool, shape (n,)
        sampling_hz : float
        beta_radps2, omega_squared : ndarray, shape (n,), optional
            From the sensor difference; absent for a one-sensor board.
        """
        lateral = lowpass(lateral_mps2, sampling_hz, self.lateral_lowpass_hz)
        speed = lowpass(forward_speed_mps, sampling_hz, self.lateral_lowpass_hz)
        walking = np.abs(speed) > self.min_speed_mps
        known = no_rotation | walking
        known_rate = np.where(walking, lateral / np.where(walking, speed, 1.0), 0.0)
        known_rate[no_rotation & ~walking] = 0.0
        if beta_radps2 is None:
            omega_raw = np.zeros(len(lateral))
        else:
            omega_raw = integrate(lowpass(beta_radps2, sampling_hz, self.beta_lowpass_hz), sampling_hz)
        if self.drift_window_s and beta_radps2 is not None and known.any():
            drift = _smoothed_drift(omega_raw, known, known_rate, window_samples(self.drift_window_s, sampling_hz))
            omega = omega_raw - drift
            resting = no_rotation & ~walking
            omega[resting] = 0.0
        else:
            omega = _bridge(omega_raw, known, known_rate)
        if self.use_centripetal and omega_squared is not None:
            size = window_samples(self.centripetal_window_s, sampling_hz)
            magnitude_sq = moving_mean(omega_squared, size)
            fast_turn = (
                ~known
                & (magnitude_sq > self.min_centripetal_radps**2)
                & (np.abs(omega) > 0.5 * self.min_centripetal_radps)
            )
            if fast_turn.any():
                known = known | fast_turn
                known_rate = np.where(fast_turn, np.sign(omega) * np.sqrt(np.maximum(magnitude_sq, 0.0)), known_rate)
                omega = _bridge(omega_raw, known, known_rate)
        self.omega_radps_ = omega
        self.walking_ = walking
        return self


def walking_axis_rad(horizontal_mps2: np.ndarray, moving: np.ndarray, sampling_hz: float) -> float:
    """Angle of the walking direction in the level board frame, rad.

    The principal axis of the horizontal acceleration while moving, after a
    2 s high-pass that removes the slow centripetal part of curved walks.
    The sign is irrelevant downstream (speed and shape are unchanged when
    both forward speed and lateral axis flip).
    """
    if moving.sum() < sampling_hz:
        return 0.0
    size = window_samples(2.0, sampling_hz)
    fast = (horizontal_mps2 - moving_mean(horizontal_mps2, size))[moving]
    cov = fast.T @ fast
    eigenvalues, eigenvectors = np.linalg.eigh(cov)
    axis = eigenvectors[:, np.argmax(eigenvalues)]
    angle = float(np.arctan2(axis[1], axis[0]))
    # Fold to (-pi/2, pi/2]: the board's own x axis is the natural forward.
    if angle > np.pi / 2:
        angle -= np.pi
    elif angle <= -np.pi / 2:
        angle += np.pi
    return angle
