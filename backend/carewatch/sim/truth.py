"""Ground truth of a simulation and its movement bouts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Truth:
    """What really happened, sample by sample and as events.

    Attributes
    ----------
    t : numpy.ndarray
        Sample times in s.
    speed : numpy.ndarray
        Horizontal speed of the board centre in m/s.
    x, y : numpy.ndarray
        Horizontal position in m; origin at the first sample, x axis along
        the initial facing direction.
    heading_rad : numpy.ndarray
        Body yaw, wrapped to [-π, π).
    still : numpy.ndarray
        True where the board neither translates nor rotates.
    bouts : list of dict
        Maximal non-still intervals: ``start``/``end`` (s), ``mean_speed``
        (m/s), ``distance_m`` (path length) and ``pattern``.
    pattern : str
        Label of the whole recording (duration-weighted over the bouts).
    falls : list of float
        Impact times in s.
    activities : list of dict
        ``type`` (sit, lie, fall, stand_up, turn) with ``start``/``end`` in s.
    """

    t: np.ndarray
    speed: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading_rad: np.ndarray
    still: np.ndarray
    bouts: list[dict]
    pattern: str
    falls: list[float]
    activities: list[dict]

    def to_json(self) -> dict:
        """JSON-serialisable dict (arrays as lists, floats rounded to 6 decimals)."""

        def rounded(values: np.ndarray) -> list:
            return np.round(values, 6).tolist()

        return {
            "t": rounded(self.t),
            "speed": rounded(self.speed),
            "x": rounded(self.x),
            "y": rounded(self.y),
            "heading_rad": rounded(self.heading_rad),
            "still": self.still.tolist(),
            "bouts": self.bouts,
            "pattern": self.pattern,
            "falls": list(self.falls),
            "activities": self.activities,
        }


def _label(start_s: float, end_s: float, labels: np.ndarray, names: list[str]) -> str:
    """Travel label with the largest time overlap, ``none`` if nothing overlaps."""
    overlap = np.minimum(labels[:, 1], end_s) - np.maximum(labels[:, 0], start_s)
    best = int(np.argmax(overlap)) if len(overlap) else -1
    return names[best] if best >= 0 and overlap[best] > 0 else "none"


def find_bouts(
    speed: np.ndarray, still: np.ndarray, sampling_hz: float, labels: list[tuple[float, float, str]]
) -> list[dict]:
    """Maximal non-still runs with their distance, mean speed and pattern."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (~still).astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2]
    distance = np.concatenate([[0.0], np.cumsum(speed)]) / sampling_hz
    table = np.array([[a, b] for a, b, _ in labels], dtype=float).reshape(-1, 2)
    names = [name for _, _, name in labels]
    bouts = []
    for s, e in zip(starts, ends):
        start_s, end_s = s / sampling_hz, e / sampling_hz
        dist = float(distance[e] - distance[s])
        bouts.append(
            {
                "start": float(start_s),
                "end": float(end_s),
                "mean_speed": float(dist / (end_s - start_s)),
                "distance_m": dist,
                "pattern": _label(start_s, end_s, table, names),
            }
        )
    return bouts
