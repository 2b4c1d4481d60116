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

    ``beta = (a1y - a2y) / d``, divided by the vertical's z component in the
    board frame to account for a tilted board.
    """
    return diff_mps2[:, 1] / (separation_m * np.clip(up[:, 2], 0.3, None))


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
    ) -> None:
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
