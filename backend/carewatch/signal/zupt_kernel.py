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
    meas = np.eye(3) * zupt_noise_mps**2
    phi = np.eye(9)
    for k in range(3):
        phi[k, 3 + k] = dt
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
        phi[3:6, 6:9] = -_skew(world) * dt
        cov = phi @ cov @ np.ascontiguousarray(phi.T) + q
        if stance[i]:
            gain = np.ascontiguousarray(cov[:, 3:6]) @ np.linalg.inv(cov[3:6, 3:6] + meas)
            error = gain @ -v
            p = p + error[0:3]
            v = v + error[3:6]
            rotation = _rotation_vector_matrix(error[6:9].copy()) @ rotation
            cov = cov - gain @ np.ascontiguousarray(cov[3:6, :])
            cov = 0.5 * (cov + cov.T)
        positions[i] = p
        velocities[i] = v
        headings[i] = np.arctan2(rotation[1, 0], rotation[0, 0])
    return p
