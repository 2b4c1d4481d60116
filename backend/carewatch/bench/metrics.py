"""Accuracy metrics: estimated analysis against simulator ground truth."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from carewatch.signal.results import Bout

MIN_WALK_M = 1.0
"""Bouts shorter than this (in truth) are postural changes, not walks."""


def procrustes_disparity(reference: np.ndarray, estimate: np.ndarray) -> float:
    """Shape disparity of two 2-D paths, invariant to translation, scale and rotation.

    Both paths are centred and scaled to unit Frobenius norm; the estimate is
    rotated onto the reference by the orthogonal Procrustes solution
    restricted to proper rotations (a mirrored path is a different shape).
    The result is the remaining sum of squared differences, 0 (same shape)
    to 1 (nothing in common); the same as :func:`scipy.spatial.procrustes`
    when no reflection is involved.
    """
    a = np.asarray(reference, dtype=float) - np.mean(reference, axis=0)
    b = np.asarray(estimate, dtype=float) - np.mean(estimate, axis=0)
    norm_a, norm_b = np.linalg.norm(a), np.linalg.norm(b)
    if norm_a < 1e-9 or norm_b < 1e-9:
        return 1.0 if (norm_a < 1e-9) != (norm_b < 1e-9) else 0.0
    a, b = a / norm_a, b / norm_b
    u, s, vt = np.linalg.svd(b.T @ a)
    if np.linalg.det(u @ vt) < 0:
        s[-1] = -s[-1]
    return float(max(0.0, 1.0 - s.sum() ** 2))


def overlap_s(a: tuple[float, float], b: tuple[float, float]) -> float:
    return max(0.0, min(a[1], b[1]) - max(a[0], b[0]))


def match_bouts(truth_bouts: list[dict], estimated_bouts: Sequence[Bout]) -> list[Bout | None]:
    """For each truth bout (the simulator's dicts), the estimated bout overlapping it most (or None)."""
    matches: list[Bout | None] = []
    for bout in truth_bouts:
        span = (bout["start"], bout["end"])
        best = max(estimated_bouts, key=lambda e: overlap_s(span, (e.start_s, e.end_s)), default=None)
        if best is not None and overlap_s(span, (best.start_s, best.end_s)) > 0.5 * (span[1] - span[0]):
            matches.append(best)
        else:
            matches.append(None)
    return matches


def path_between(t: np.ndarray, x: np.ndarray, y: np.ndarray, start_s: float, end_s: float, step: int) -> np.ndarray:
    inside = np.flatnonzero((t >= start_s) & (t < end_s))[::step]
    return np.column_stack([x[inside], y[inside]])


def recording_metrics(truth, result, fall_window_s: float = 3.0, path_hz: float = 4.0) -> dict:
    """All per-recording figures of the accuracy benchmark."""
    n = min(len(truth.speed), len(result.speed))
    t = np.asarray(truth.t[:n])
    speed_err = result.speed[:n].astype(float) - np.asarray(truth.speed[:n])
    step = max(1, int(round(result.sampling_hz / path_hz)))
    tx, ty = np.asarray(truth.x[:n]), np.asarray(truth.y[:n])
    ex, ey = result.x[:n].astype(float), result.y[:n].astype(float)

    bout_speed_errors, bout_disparities, bout_patterns = [], [], []
    for truth_bout, estimated in zip(truth.bouts, match_bouts(truth.bouts, result.bouts)):
        if truth_bout["distance_m"] < MIN_WALK_M:
            continue  # sitting down, lying down: no walk whose speed or shape could be judged
        reference = path_between(t, tx, ty, truth_bout["start"], truth_bout["end"], step)
        if estimated is None:
            bout_speed_errors.append(1.0)
            bout_disparities.append(1.0)
            bout_patterns.append(False)
            continue
        true_speed = truth_bout["mean_speed"]
        estimated_mean = float(np.mean(result.speed[:n][(t >= truth_bout["start"]) & (t < truth_bout["end"])]))
        bout_speed_errors.append(abs(estimated_mean - true_speed) / max(true_speed, 1e-6))
        bout_disparities.append(
            procrustes_disparity(reference, path_between(t, ex, ey, truth_bout["start"], truth_bout["end"], step))
        )
        bout_patterns.append(estimated.pattern == truth_bout["pattern"])

    moving = ~np.asarray(truth.still[:n])
    whole = (
        procrustes_disparity(np.column_stack([tx, ty])[::step], np.column_stack([ex, ey])[::step])
        if float(np.sum(np.asarray(truth.speed[:n]))) / result.sampling_hz >= 1.0
        else None
    )
    found = [any(abs(e.t_s - fall) <= fall_window_s for e in result.events) for fall in truth.falls]
    false_events = [e for e in result.events if not any(abs(e.t_s - fall) <= fall_window_s for fall in truth.falls)]
    return {
        "speed_rmse_mps": float(np.sqrt(np.mean(speed_err**2))),
        "bout_speed_rel_errors": bout_speed_errors,
        "bout_disparities": bout_disparities,
        "bout_pattern_hits": bout_patterns,
        "whole_disparity": whole,
        "still_agreement": float(np.mean(result.still[:n] == ~moving)),
        "pattern_hit": result.pattern.label == truth.pattern,
        "falls_total": len(truth.falls),
        "falls_found": int(sum(found)),
        "false_falls": len(false_events),
    }
