"""What the analysis of one window hands to the store: typed rows, not dicts read by key or tuples by position.

The worker builds them (``carewatch.worker.analyse``); ``windows.repository.write_results``
turns them into rows of ``window_results``, ``bouts`` and ``detected_events``.
Times are UTC; seconds, metres and m/s as the names say.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from datetime import datetime
from typing import Any


@dataclass(frozen=True)
class MinuteStats:
    """One minute of a window (stored in ``window_results.minutes``; the rules read it back as JSON)."""

    t: float  # start, epoch seconds
    covered_s: float
    moving_s: float
    still_s: float
    distance_m: float
    mean_speed_mps: float
    max_speed_mps: float


@dataclass(frozen=True)
class BoutRow:
    """A walking bout that starts in the window."""

    start_at: datetime
    end_at: datetime
    mean_speed_mps: float
    distance_m: float
    pattern: str | None  # None: the board cannot see heading
    confidence: float | None
    path: dict[str, Any] | None  # {"t": [...], "x": [...], "y": [...]} of the trajectory shape
    heading_source: str = "pair"

    @property
    def duration_s(self) -> float:
        return (self.end_at - self.start_at).total_seconds()


@dataclass(frozen=True)
class EventRow:
    """An event (a fall) detected in the window."""

    kind: str
    at: datetime
    details: dict[str, Any]


@dataclass(frozen=True)
class WindowSummary:
    """The window's row of ``window_results`` (less its ids)."""

    local_day: str
    local_hour: int
    frames: int
    covered_s: float
    active_s: float
    still_s: float
    distance_m: float
    n_bouts: int
    night_active_s: float
    pattern_s: dict[str, float]
    speed_1hz_mps: list[float | None]
    minutes: tuple[MinuteStats, ...]
    noise: dict[str, Any]
    still_gravity: dict[str, dict[str, float]]
    pattern: dict[str, Any]
    worker: str
    mount_warning: str | None = None

    def row(self) -> dict[str, Any]:
        """Column values (the minutes as the JSON list the column holds)."""
        return {**row_of(self), "minutes": [asdict(m) for m in self.minutes]}


def row_of(item: BoutRow | EventRow | WindowSummary) -> dict[str, Any]:
    """Column values, shallow (a bout's path is not copied)."""
    return {name: getattr(item, name) for name in item.__dataclass_fields__}
