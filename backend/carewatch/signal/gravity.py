"""Stage 4: gravity cancellation and the level (horizontal) frame.

While the board moves at constant velocity its averaged reading is gravity
plus the residual sensor bias.  Averaging it over each anchor run and
interpolating linearly between runs (the paper's heuristic filter applied to
acceleration) removes both; the direction of that vector is the board's tilt.
"""

from __future__ import annotations

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2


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
    cumulative = np.vstack([np.zeros((1, k)), np.cumsum(values, axis=0)])
    means = (cumulative[run_bounds[:, 1]] - cumulative[run_bounds[:, 0]]) / (
        run_bounds[:, 1] - run_bounds[:, 0]
    )[:, None]
    knots_x = np.column_stack([run_bounds[:, 0], run_bounds[:, 1] - 1]).ravel().astype(float)
    knots_y = np.repeat(means, 2, axis=0)
    index = np.arange(n, dtype=float)
    return np.column_stack([np.interp(index, knots_x, knots_y[:, j]) for j in range(k)])


def level_frame_components(linear_mps2: np.ndarray, gravity_mps2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split board-frame acceleration into horizontal and vertical parts.

    The horizontal axes are the board's x axis projected onto the horizontal
    plane (``e1``) and ``up × e1`` (``e2``); they yaw with the board.

    Parameters
    ----------
    linear_mps2 : ndarray, shape (n, 3)
        Acceleration with gravity removed, board frame, m/s².
    gravity_mps2 : ndarray, shape (n, 3)
        Gravity reaction (the reading at rest), board frame, m/s².

    Returns
    -------
    horizontal_mps2 : ndarray, shape (n, 2)
    up : ndarray, shape (n, 3)
        Unit vertical (pointing up) in the board frame.
    """
    norm = np.linalg.norm(gravity_mps2, axis=1, keepdims=True)
    up = gravity_mps2 / np.where(norm > 0.1 * STANDARD_GRAVITY_MPS2, norm, np.inf)
    up[~np.isfinite(up).all(axis=1)] = (0.0, 0.0, 1.0)
    e1 = -up[:, 0:1] * up
    e1[:, 0] += 1.0
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-9)
    e2 = np.cross(up, e1)
    horizontal = np.column_stack([(linear_mps2 * e1).sum(axis=1), (linear_mps2 * e2).sum(axis=1)])
    return horizontal, up
