"""Stage 4: gravity cancellation and the level (horizontal) frame.

While the board moves at constant velocity its averaged reading is gravity
plus the residual sensor bias.  Averaging it over each anchor run and
interpolating linearly between runs (the paper's heuristic filter applied to
acceleration) removes both; the direction of that vector is the board's tilt.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.signal.windows import lowpass, mask_from_runs


def interpolate_between_runs(values: np.ndarray, run_bounds: np.ndarray, n: int) -> np.ndarray:
    """Piecewise-linear curve: each run's mean inside it, linear in between.

    Parameters
    ----------
    values : ndarray, shape (n, k)
        Signal whose run means define the curve.
    run_bounds : ndarray, shape (r, 2)
        Half-open anchor runs.
    n : int
        Length of the output.

    Returns
    -------
    ndarray, shape (n, k)
        Constant before the first and after the last run; without runs the
        whole-record mean.
    """
    k = values.shape[1]
    if len(run_bounds) == 0:
        return np.broadcast_to(values.mean(axis=0), (n, k)).copy()
    means = run_means(values, run_bounds)
    knots_x = np.column_stack([run_bounds[:, 0], run_bounds[:, 1] - 1]).ravel().astype(float)
    knots_y = np.repeat(means, 2, axis=0)
    index = np.arange(n, dtype=float)
    return np.column_stack([np.interp(index, knots_x, knots_y[:, j]) for j in range(k)])


def level_frame_components(
    linear_mps2: np.ndarray, gravity_mps2: np.ndarray, *, reference_axis: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Split board-frame acceleration into horizontal and vertical parts.

    The horizontal axes are the board's ``reference_axis`` projected onto
    the horizontal plane (``e1``) and ``up × e1`` (``e2``); they yaw with the
    board.  The reference must be far from vertical: the projection of a
    near-vertical axis swings in azimuth with every degree of tilt
    (:func:`horizontal_reference_axis`).

    Parameters
    ----------
    linear_mps2 : ndarray, shape (n, 3)
        Acceleration with gravity removed, board frame, m/s².
    gravity_mps2 : ndarray, shape (n, 3)
        Gravity reaction (the reading at rest), board frame, m/s².
    reference_axis : int
        The board axis (0, 1, 2 for x, y, z) that defines ``e1``.

    Returns
    -------
    horizontal_mps2 : ndarray, shape (n, 2)
    up : ndarray, shape (n, 3)
        Unit vertical (pointing up) in the board frame.
    """
    norm = np.linalg.norm(gravity_mps2, axis=1, keepdims=True)
    up = gravity_mps2 / np.where(norm > 0.1 * STANDARD_GRAVITY_MPS2, norm, np.inf)
    up[~np.isfinite(up).all(axis=1)] = (0.0, 0.0, 1.0)
    e1 = -up[:, reference_axis : reference_axis + 1] * up
    e1[:, reference_axis] += 1.0
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-9)
    e2 = np.cross(up, e1)
    horizontal = np.column_stack([(linear_mps2 * e1).sum(axis=1), (linear_mps2 * e2).sum(axis=1)])
    return horizontal, up


def horizontal_reference_axis(gravity_mps2: np.ndarray) -> int:
    """The board axis closest to horizontal on average: x on a flat board, y or z on an upright belt clip.

    Parameters
    ----------
    gravity_mps2 : ndarray, shape (n, 3)
        Gravity reaction, board frame, m/s².

    Returns
    -------
    int
        0, 1 or 2; x when ``gravity_mps2`` is empty or x is within 45° of horizontal.
    """
    if len(gravity_mps2) == 0:
        return 0
    up = gravity_mps2 / np.maximum(np.linalg.norm(gravity_mps2, axis=1, keepdims=True), 1e-9)
    verticality = np.abs(up).mean(axis=0)
    # The board's x stays the reference unless it is the steep one: a flat or tilted board keeps its frame.
    return 0 if verticality[0] < np.sqrt(0.5) else int(np.argmin(verticality))


def run_means(values: np.ndarray, run_bounds: np.ndarray) -> np.ndarray:
    """Mean of ``values`` (n, k) over each half-open run."""
    cumulative = np.vstack([np.zeros((1, values.shape[1])), np.cumsum(values, axis=0)])
    return (cumulative[run_bounds[:, 1]] - cumulative[run_bounds[:, 0]]) / (run_bounds[:, 1] - run_bounds[:, 0])[
        :, None
    ]


def track_gravity(
    acc_mps2: np.ndarray,
    anchor_runs: np.ndarray,
    sampling_hz: float,
    posture_change_deg: float = 7.0,
    hold_deg: float = 10.0,
    lowpass_hz: float = 1.0,
    settle_s: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Gravity reaction in the board frame for every sample.

    Between anchors whose gravity directions agree (walking on a level
    floor: the board only yaws, so gravity is fixed in the board frame) the
    anchors are interpolated linearly.  Across a posture change (sitting,
    lying, a fall: directions differ by more than ``posture_change_deg``)
    linear interpolation would smear the tilt over the whole gap (a walk
    that ends in a fall would be given the lying tilt).  There the earlier
    anchor's gravity is held until the low-passed reading leaves it by more
    than ``hold_deg`` (at most a quarter of the change), the later anchor's from when the reading arrives
    within ``hold_deg`` of it, and only during the transition in between
    does the direction follow the low-passed reading (with the interpolated
    magnitude).  Before the first and after the last anchor the same applies
    with one anchor.

    Parameters
    ----------
    acc_mps2 : ndarray, shape (n, 3)
    anchor_runs : ndarray, shape (r, 2)
    sampling_hz : float
    posture_change_deg, hold_deg : float
    lowpass_hz : float
        Cut-off of the tilt follower, Hz.

    Returns
    -------
    gravity_mps2 : ndarray, shape (n, 3)
    transition : ndarray of bool, shape (n,)
        Samples of posture transitions (where the tilt was followed).
    """
    n = len(acc_mps2)
    gravity = interpolate_between_runs(acc_mps2, anchor_runs, n)
    transition = np.zeros(n, dtype=bool)
    if len(anchor_runs) == 0:
        return gravity, transition
    means = run_means(acc_mps2, anchor_runs)
    unit = means / np.maximum(np.linalg.norm(means, axis=1, keepdims=True), 1e-9)
    changes = np.flatnonzero(np.einsum("ij,ij->i", unit[:-1], unit[1:]) < np.cos(np.deg2rad(posture_change_deg)))
    # (first sample, end sample, anchor run before, anchor run after): None at either end of the recording
    gaps: list[tuple[int, int, int | None, int | None]] = [
        (anchor_runs[k, 1], anchor_runs[k + 1, 0], int(k), int(k) + 1) for k in changes
    ]
    gaps += [(0, anchor_runs[0, 0], None, 0), (anchor_runs[-1, 1], n, len(anchor_runs) - 1, None)]
    pad = int(sampling_hz)
    settle = max(1, int(round(settle_s * sampling_hz)))
    for lo, hi, before, after in gaps:
        if hi - lo < 2:
            continue
        if before is not None and after is not None:
            change_deg = np.rad2deg(np.arccos(np.clip(unit[before] @ unit[after], -1.0, 1.0)))
            hold_cos = np.cos(np.deg2rad(min(hold_deg, change_deg / 4)))
        else:
            hold_cos = np.cos(np.deg2rad(hold_deg))
        a, b = max(0, lo - pad), min(n, hi + pad)
        smooth = lowpass(acc_mps2[a:b], sampling_hz, lowpass_hz)[lo - a : hi - a]
        direction = smooth / np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-9)
        near_before = direction @ unit[before] >= hold_cos if before is not None else np.zeros(hi - lo, bool)
        departure = int(np.argmin(near_before)) if not near_before.all() else hi - lo
        stop = hi - lo
        if after is not None:
            # Arrived: within hold of the later posture for settle_s on end
            # (a walk's speed ramps tilt the low-passed reading only briefly).
            away = np.concatenate([(direction @ unit[after] < hold_cos).astype(np.int32), np.zeros(settle, np.int32)])
            away_ahead = np.convolve(away, np.ones(settle, np.int32), mode="valid")[: hi - lo]
            settled = np.flatnonzero(away_ahead[departure:] == 0)
            stop = departure + int(settled[0]) if len(settled) else hi - lo
            gravity[lo + stop : hi] = means[after]
        still_before = np.flatnonzero(near_before[:stop])
        start = int(still_before[-1]) + 1 if len(still_before) else 0
        if before is not None:
            gravity[lo : lo + start] = means[before]
        if stop > start:
            magnitude = np.linalg.norm(gravity[lo + start : lo + stop], axis=1, keepdims=True)
            gravity[lo + start : lo + stop] = direction[start:stop] * magnitude
            transition[lo + start : lo + stop] = True
    return gravity, transition


def relative_attitudes(gyro_radps: np.ndarray, sampling_hz: float) -> Rotation:
    """Board attitude at every sample relative to the first one, from its angular rate.

    ``C[k] = R_0 R_1 … R_{k-1}`` with ``R_i`` the rotation over sample ``i``
    (``exp(w_i / fs)``, board frame); a vector fixed in the world reads
    ``C[t]ᵀ C[a] v_a`` at ``t`` if it read ``v_a`` at ``a``.  The product is a
    parallel prefix scan (log2 n vectorised compositions), exact where the
    first-order sum of rates is not: a leaning trunk that turns 180° about the
    vertical keeps its lean in the board frame, a summed rate would not.

    Parameters
    ----------
    gyro_radps : ndarray, shape (n, 3)
        Angular rate, offset removed, board frame, rad/s.
    sampling_hz : float

    Returns
    -------
    scipy.spatial.transform.Rotation, n rotations
    """
    n = len(gyro_radps)
    steps = Rotation.from_rotvec(np.vstack([np.zeros((1, 3)), gyro_radps[:-1] / sampling_hz])).as_quat()
    shift = 1
    while shift < n:
        combined = (Rotation.from_quat(steps[:-shift]) * Rotation.from_quat(steps[shift:])).as_quat()
        steps = np.vstack([steps[:shift], combined])
        shift *= 2
    return Rotation.from_quat(steps)


def gyro_gravity(
    gravity_mps2: np.ndarray,
    gyro_radps: np.ndarray,
    anchor_runs: np.ndarray,
    sampling_hz: float,
    *,
    keep: np.ndarray | None = None,
) -> np.ndarray:
    """Gravity in the board frame between anchors, carried by a gyroscope.

    Between rests a walking trunk leans forward and pitches and rolls at
    every step: gravity moves in the board frame by a few degrees, which
    the interpolation between rests misses (1° is 0.17 m/s² read as
    acceleration).  From each anchor the board's attitude is carried forward
    (and from the next anchor backward) by :func:`relative_attitudes`, and
    the two carried vectors are blended linearly in time, which spreads the
    gyroscope's residual offset as the baseline spreads velocity drift.

    Parameters
    ----------
    gravity_mps2 : ndarray, shape (n, 3)
        First estimate (e.g. :func:`track_gravity`), board frame, m/s².
    gyro_radps : ndarray, shape (n, 3)
        Angular rate, offset removed, board frame, rad/s.
    anchor_runs : ndarray, shape (r, 2)
        Rests, where the first estimate is the reading itself.
    sampling_hz : float
    keep : ndarray of bool, shape (n,), optional
        Samples whose first estimate is kept (posture transitions, followed
        by the reading).

    Returns
    -------
    ndarray, shape (n, 3)
    """
    n = len(gravity_mps2)
    if len(anchor_runs) == 0 or n == 0:
        return gravity_mps2
    index = np.arange(n)
    starts, stops = anchor_runs[:, 0], anchor_runs[:, 1]
    before = np.searchsorted(stops, index, side="right") - 1  # the last anchor ending at or before t
    after = np.searchsorted(starts, index, side="right")  # the first anchor starting after t
    gap = ~mask_from_runs(anchor_runs, n)
    if keep is not None:
        gap &= ~keep
    if not gap.any():
        return gravity_mps2
    a_end = np.where(before >= 0, stops[np.maximum(before, 0)] - 1, -1)
    b_start = np.where(after < len(anchor_runs), starts[np.minimum(after, len(starts) - 1)], -1)
    attitude = relative_attitudes(gyro_radps, sampling_hz)
    fwd = gap & (a_end >= 0)
    bwd = gap & (b_start >= 0)
    carried_fwd = np.zeros((n, 3))
    carried_bwd = np.zeros((n, 3))
    if fwd.any():
        world = attitude[a_end[fwd]].apply(gravity_mps2[a_end[fwd]])
        carried_fwd[fwd] = attitude[index[fwd]].apply(world, inverse=True)
    if bwd.any():
        world = attitude[b_start[bwd]].apply(gravity_mps2[b_start[bwd]])
        carried_bwd[bwd] = attitude[index[bwd]].apply(world, inverse=True)
    estimate = gravity_mps2.copy()
    both = fwd & bwd
    weight = (index[both] - a_end[both]) / np.maximum(b_start[both] - a_end[both], 1)
    estimate[both] = (1 - weight[:, None]) * carried_fwd[both] + weight[:, None] * carried_bwd[both]
    estimate[fwd & ~bwd] = carried_fwd[fwd & ~bwd]
    estimate[bwd & ~fwd] = carried_bwd[bwd & ~fwd]
    return estimate
