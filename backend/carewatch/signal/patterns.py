"""Travel-pattern classification after Martino-Saltzman.

Labels: ``direct`` (one place to another without diversion), ``pacing``
(back and forth within a limited area, ≥ 3 legs), ``lapping`` (circling:
one way round at least ``MIN_LAPS`` = 0.8 times, so a single circle around a
table counts; haphazard travel turns both ways and its net turning stays
below one lap), ``random`` (haphazard travel to many places) and
``none`` (no travel worth the name).

The features are invariant to rotation and translation and insensitive to
moderate scale errors, jitter and drift, so they work on paths reconstructed
by double integration: the path is smoothed in time, resampled by arc
length, and described by

* straightness = net displacement / path length,
* reversals: places where the direction before and after differ ≥ 150°,
* corners: places where they differ ≥ 35° (reversals included),
* laps = |signed turning outside reversals| / 2π, and its consistency =
  |signed turning| / total absolute turning (1 for circling one way).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from carewatch.signal.results import Bout, PatternSummary

MIN_PATH_M = 1.0
BIN_S = 0.1
SMOOTH_BINS = 5
STEP_M = 0.2
CORNER_ARM_M = 0.6
CORNER_RAD = np.deg2rad(35.0)
REVERSAL_RAD = np.deg2rad(150.0)
MIN_LAPS = 0.8
MIN_CONSISTENCY = 0.7
DIRECT_STRAIGHTNESS = 0.7
PACING_REVERSAL_SHARE = 0.6
PATTERNS = ("direct", "pacing", "lapping", "random", "none")


def _smooth(t: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Average into 0.1 s bins, then a 0.5 s moving average; points (m, 2)."""
    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    order = np.argsort(t[ok], kind="stable")
    t, x, y = t[ok][order], x[ok][order], y[ok][order]
    if len(t) < 2:
        return np.stack([x, y], axis=1)
    index = np.floor((t - t[0]) / BIN_S).astype(np.int64)
    count = np.bincount(index)
    filled = count > 0
    # weighted bincount sums are float64 (numpy's stub says intp for every bincount)
    points: np.ndarray = np.stack([np.bincount(index, x)[filled], np.bincount(index, y)[filled]], axis=1)
    points /= count[filled][:, None]
    if len(points) <= SMOOTH_BINS:
        return points
    kernel = np.ones(SMOOTH_BINS) / SMOOTH_BINS
    inner = [np.convolve(points[:, k], kernel, mode="valid") for k in range(2)]
    return np.concatenate([points[:1], np.stack(inner, axis=1), points[-1:]])


def _resample(points: np.ndarray, step_m: float) -> tuple[np.ndarray, float]:
    """Points equally spaced by arc length, and the path length in m."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(arc[-1])
    n = max(2, int(length / step_m) + 1)
    s = np.linspace(0.0, length, n)
    return np.stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])], axis=1), length


def _angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return np.arctan2(cross, np.sum(a * b, axis=1))


def _direction_change(path: np.ndarray, arm: int) -> np.ndarray:
    """Angle (rad) between the chords ``arm`` points before and after each point."""
    before = path[arm:-arm] - path[: -2 * arm]
    after = path[2 * arm :] - path[arm:-arm]
    return np.abs(_angle_between(before, after))


def _events(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def path_features(t: np.ndarray, x: np.ndarray, y: np.ndarray) -> dict:
    """Scale-robust shape features of a path (see module docstring).

    Parameters
    ----------
    t : numpy.ndarray
        Times in s (ascending).
    x, y : numpy.ndarray
        Horizontal position in m (any frame).

    Returns
    -------
    dict
        ``length_m``, ``straightness``, ``reversals``, ``corners``, ``laps``,
        ``consistency``.
    """
    points = _smooth(np.asarray(t, float), np.asarray(x, float), np.asarray(y, float))
    if len(points) < 2:
        return {"length_m": 0.0, "straightness": 1.0, "reversals": 0, "corners": 0, "laps": 0.0, "consistency": 0.0}
    path, length = _resample(points, STEP_M)
    net = float(np.hypot(*(path[-1] - path[0])))
    features = {
        "length_m": length,
        "straightness": net / length if length > 0 else 1.0,
        "reversals": 0,
        "corners": 0,
        "laps": 0.0,
        "consistency": 0.0,
    }
    arm = int(round(CORNER_ARM_M / STEP_M))
    if len(path) < 2 * arm + 1:
        return features
    change = _direction_change(path, arm)
    if len(path) >= 4 * arm + 1:  # longer arms see through a drifting hairpin
        change[arm:-arm] = np.maximum(change[arm:-arm], _direction_change(path, 2 * arm))
    corner_events = _events(change >= CORNER_RAD)
    reversal_events = [(a, b) for a, b in corner_events if change[a:b].max() >= REVERSAL_RAD]
    heading = np.arctan2(*np.diff(path, axis=0)[:, ::-1].T)
    turning = np.angle(np.exp(1j * np.diff(heading)))
    kept = np.ones(len(turning), dtype=bool)
    for a, b in reversal_events:
        kept[max(0, a - 1) : b + 2 * arm] = False
    total = np.sum(turning[kept])
    features["corners"] = len(corner_events)
    features["reversals"] = len(reversal_events)
    features["laps"] = float(abs(total) / (2.0 * np.pi))
    features["consistency"] = float(abs(total) / max(np.sum(np.abs(turning[kept])), 1e-9))
    return features


def classify_path(t: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[str, float]:
    """Travel pattern of one bout's path.

    Parameters
    ----------
    t : numpy.ndarray
        Times in s.
    x, y : numpy.ndarray
        Horizontal position in m; scale, rotation and translation do not matter.

    Returns
    -------
    tuple of (str, float)
        Label (``direct``, ``pacing``, ``lapping``, ``random`` or ``none``)
        and a confidence in 0..1.
    """
    f = path_features(t, x, y)
    if f["length_m"] < MIN_PATH_M:
        return "none", float(np.clip(1.0 - 0.5 * f["length_m"] / MIN_PATH_M, 0.5, 1.0))
    if f["laps"] >= MIN_LAPS and f["consistency"] >= MIN_CONSISTENCY:
        return "lapping", float(np.clip(0.5 + 0.5 * (f["laps"] - MIN_LAPS) / 0.5, 0.5, 1.0))
    if f["reversals"] >= 2 and f["reversals"] >= PACING_REVERSAL_SHARE * f["corners"]:
        share = f["reversals"] / max(f["corners"], 1)
        return "pacing", float(np.clip(0.5 + 0.5 * min(share, (f["reversals"] - 1) / 3.0), 0.5, 1.0))
    if f["straightness"] >= DIRECT_STRAIGHTNESS:  # a short hook at one end is still direct
        margin = (f["straightness"] - DIRECT_STRAIGHTNESS) / (1.0 - DIRECT_STRAIGHTNESS)
        return "direct", float(np.clip(0.5 + 0.5 * margin / 0.5, 0.5, 1.0))
    margin = (DIRECT_STRAIGHTNESS - f["straightness"]) / DIRECT_STRAIGHTNESS
    return "random", float(np.clip(0.5 + 0.5 * (margin / 0.5 + f["corners"] / 6.0) / 2.0, 0.5, 1.0))


def recording_pattern(bouts: Sequence[Bout]) -> PatternSummary:
    """Travel pattern of a whole recording from its classified bouts.

    Parameters
    ----------
    bouts : sequence of Bout

    Returns
    -------
    PatternSummary
        The travel label with the largest total bout duration (``none``
        bouts count only when no travel bout exists; ``none`` without bouts)
        and its confidence: duration share times the mean bout confidence.
    """
    label, confidence = _dominant_pattern((bout.duration_s, bout.pattern, bout.confidence) for bout in bouts)
    return PatternSummary(label=label, confidence=confidence)


def classify_recording(bouts: list[dict]) -> tuple[str, float]:
    """:func:`recording_pattern` of bouts given as dicts (the simulator's ground truth).

    Parameters
    ----------
    bouts : list of dict
        ``start`` and ``end`` in s, ``pattern`` and optional ``confidence``.

    Returns
    -------
    tuple of (str, float)
        The label and its confidence.
    """
    return _dominant_pattern(
        (float(bout["end"]) - float(bout["start"]), bout.get("pattern", "none"), float(bout.get("confidence", 1.0)))
        for bout in bouts
    )


def _dominant_pattern(bouts: Iterable[tuple[float, str, float]]) -> tuple[str, float]:
    """Label and confidence of bouts given as ``(duration_s, pattern, confidence)``."""
    totals: dict[str, list[float]] = {}
    for duration_s, pattern, confidence in bouts:
        duration = max(duration_s, 0.0)
        entry = totals.setdefault(pattern, [0.0, 0.0])
        entry[0] += duration
        entry[1] += duration * confidence
    if not totals:
        return "none", 1.0
    travel = {k: v for k, v in totals.items() if k != "none" and v[0] > 0}
    pool = travel or {"none": totals.get("none", [0.0, 0.0])}
    best = max(pool, key=lambda k: pool[k][0])
    weight, weighted_conf = pool[best]
    if weight <= 0:
        return best, 1.0
    share = weight / sum(v[0] for v in pool.values())
    return best, float(share * weighted_conf / weight)
