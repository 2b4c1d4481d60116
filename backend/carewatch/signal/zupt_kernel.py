"""The ZUPT error-state Kalman filter's sample loop, compiled (numba).

The filter is recursive (each sample's covariance needs the last one's), so
it cannot be written as array operations; in Python its 9 × 9 covariance
update cost 80 µs a sample, 38 times the whole clothing pipeline.  numba
compiles this loop to machine code (the usual choice in this field: gaitmap
compiles its filters with it) without a C toolchain at install time, and
``cache=True`` keeps the compiled code between processes.  The reference is
:meth:`carewatch.signal.zupt.ZuptKalman._run_reference`, the Python loop it
replaces; the tests check that the two agree on real recordings.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2], out[1, 2] = -v[2], v[1], -v[0]
    out[1, 0], out[2, 0], out[2, 1] = v[2], -v[1], v[0]
    return out


@njit(cache=True)
def _rotation_vector_matrix(phi: np.ndarray) -> np.ndarray:
    angle = np.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    k = _skew(phi)
    if angle < 1e-9:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(angle) / angle) * k + ((1.0 - np.cos(angle)) / angle**2) * (k @ k)


@njit(cache=True)
def _propagate(cov: np.ndarray, work: np.ndarray, coupling: np.ndarray, dt: float) -> None:
    """``P ← Φ P Φᵀ`` in place, for ``Φ = I + A`` whose only blocks are ``dt I`` (position from
    velocity) and ``coupling`` (velocity from attitude): block sums, no 9 × 9 products."""
    for c in range(9):
        for r in range(3):
            work[r, c] = cov[r, c] + dt * cov[r + 3, c]
        for r in range(3):
            acc = cov[r + 3, c]
            for k in range(3):
                acc += coupling[r, k] * cov[6 + k, c]
            work[r + 3, c] = acc
        for r in range(6, 9):
            work[r, c] = cov[r, c]
    for r in range(9):
        for j in range(3):
            cov[r, j] = work[r, j] + dt * work[r, j + 3]
        for j in range(3):
            acc = work[r, j + 3]
            for k in range(3):
                acc += work[r, 6 + k] * coupling[j, k]
            cov[r, j + 3] = acc
        for j in range(6, 9):
            cov[r, j] = work[r, j]


@njit(cache=True)
def _inverse3(m: np.ndarray, out: np.ndarray) -> None:
    """The inverse of a 3 × 3 matrix (adjugate over determinant) into ``out``."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    inv_det = 1.0 / (a * co0 + b * co1 + c * co2)
    out[0, 0], out[0, 1], out[0, 2] = co0 * inv_det, (c * h - b * i) * inv_det, (b * f - c * e) * inv_det
    out[1, 0], out[1, 1], out[1, 2] = co1 * inv_det, (a * i - c * g) * inv_det, (c * d - a * f) * inv_det
    out[2, 0], out[2, 1], out[2, 2] = co2 * inv_det, (b * g - a * h) * inv_det, (a * e - b * d) * inv_det


@njit(cache=True)
def _zero_velocity_update(
    cov: np.ndarray, gain: np.ndarray, inverse: np.ndarray, noise_var: float, error: np.ndarray, v: np.ndarray
) -> None:
    """The Kalman update for a measured zero velocity (``H = [0 I 0]``): ``error`` and ``cov`` in place."""
    innovation = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            innovation[r, c] = cov[3 + r, 3 + c] + (noise_var if r == c else 0.0)
    _inverse3(innovation, inverse)
    for r in range(9):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += cov[r, 3 + k] * inverse[k, c]
            gain[r, c] = acc
    for r in range(9):
        error[r] = -(gain[r, 0] * v[0] + gain[r, 1] * v[1] + gain[r, 2] * v[2])
    for c in range(9):
        row0, row1, row2 = cov[3, c], cov[4, c], cov[5, c]
        for r in range(9):
            cov[r, c] -= gain[r, 0] * row0 + gain[r, 1] * row1 + gain[r, 2] * row2
    for r in range(9):
        for c in range(r + 1, 9):
            mean = 0.5 * (cov[r, c] + cov[c, r])
            cov[r, c] = mean
            cov[c, r] = mean


@njit(cache=True)
def zupt_movement(
    acc: np.ndarray,
    steps: np.ndarray,
    stance: np.ndarray,
    dt: float,
    rotation_in: np.ndarray,
    p_in: np.ndarray,
    gravity_mps2: float,
    acc_noise_mps2: float,
    rate_noise_radps: float,
    zupt_noise_mps: float,
    initial_tilt_rad: float,
    longest: int,
    positions: np.ndarray,
    velocities: np.ndarray,
    headings: np.ndarray,
    unanchored: np.ndarray,
) -> np.ndarray:
    """One movement through the filter, written into the output arrays; returns the last position.

    Arguments as :meth:`ZuptKalman._run_reference` with the rotation of each
    sample precomputed (``steps``, (n, 3, 3)) and the noises as numbers.
    """
    gravity = np.array([0.0, 0.0, gravity_mps2])
    rotation = rotation_in.copy()
    p = p_in.copy()
    v = np.zeros(3)
    start_cov = np.zeros((9, 9))
    start_cov[6, 6] = initial_tilt_rad**2
    start_cov[7, 7] = initial_tilt_rad**2
    start_cov[8, 8] = 1e-6
    cov = start_cov.copy()
    q = np.zeros((9, 9))
    for k in range(3, 6):
        q[k, k] = acc_noise_mps2**2 * dt
    for k in range(6, 9):
        q[k, k] = rate_noise_radps**2 * dt
    noise_var = zupt_noise_mps**2
    work = np.empty((9, 9))
    gain = np.empty((9, 3))
    inverse = np.empty((3, 3))
    error = np.empty(9)
    since_stance = 0
    for i in range(acc.shape[0]):
        since_stance = 0 if stance[i] else since_stance + 1
        if since_stance > longest:
            v = np.zeros(3)
            cov = start_cov.copy()
            unanchored[i] = True
            positions[i] = p
            velocities[i] = v
            headings[i] = np.arctan2(rotation[1, 0], rotation[0, 0])
            continue
        rotation = rotation @ steps[i]
        world = rotation @ acc[i]
        v_new = v + (world - gravity) * dt
        p = p + (v + v_new) * (0.5 * dt)
        v = v_new
        _propagate(cov, work, -_skew(world) * dt, dt)
        for k in range(3, 9):
            cov[k, k] += q[k, k]
        if stance[i]:
            _zero_velocity_update(cov, gain, inverse, noise_var, error, v)
            p = p + error[0:3]
            v = v + error[3:6]
            rotation = _rotation_vector_matrix(error[6:9].copy()) @ rotation
        positions[i] = p
        velocities[i] = v
        headings[i] = np.arctan2(rotation[1, 0], rotation[0, 0])
    return p


@njit(cache=True)
def pair_rate_swing(
    angular_acc: np.ndarray,
    extra: np.ndarray,
    rotation_in: np.ndarray,
    dt: float,
    max_tilt_ratio: float,
    max_rate_radps: float,
    rates: np.ndarray,
) -> np.ndarray:
    """:meth:`carewatch.signal.foot.PairRate._integrate_reference` compiled: the rates into ``rates``,
    the last attitude returned."""
    rotation = rotation_in.copy()
    omega = np.zeros(3)
    for i in range(angular_acc.shape[0]):
        ratio = rotation[2, 0] / max(rotation[2, 2], 1e-3)
        omega[0] = omega[2] * min(max_tilt_ratio, max(-max_tilt_ratio, ratio))
        pitch = omega[1] + (angular_acc[i, 1] + omega[0] * omega[2]) * dt
        omega[2] += (angular_acc[i, 2] - omega[0] * omega[1]) * dt
        omega[1] = pitch
        for k in range(3):
            omega[k] = min(max_rate_radps, max(-max_rate_radps, omega[k]))
            rates[i, k] = omega[k] + extra[i, k]
        rotation = rotation @ _rotation_vector_matrix(rates[i] * dt)
    return rotation
