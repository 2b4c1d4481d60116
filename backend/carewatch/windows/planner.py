"""The window planner's rules, without a database: which grid cells new chunks touch, which windows
they open or re-open, and which finished windows are stale.

:func:`carewatch.windows.repository.plan_windows` reads the chunks, the
assignments and the existing windows, calls these functions and writes what
they decide.  Times are aware UTC datetimes; a window is keyed by
``(device_id, start_at)``.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

from carewatch.windows.enums import WindowStatus

EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
WindowKey = tuple[int, datetime]  # (device_id, start_at)
Piece = tuple[datetime, datetime, int | None]  # (start, end, patient or None): see assignment_pieces


def floor_time(at: datetime, step_s: float) -> datetime:
    """``at`` rounded down to the UTC grid of ``step_s``."""
    return EPOCH + timedelta(seconds=(at - EPOCH).total_seconds() // step_s * step_s)


@dataclass(frozen=True, slots=True)
class Assignment:
    """A board worn by a patient from ``start_at`` until ``end_at`` (None: still worn)."""

    start_at: datetime
    end_at: datetime | None
    patient_id: int


def patient_at(assignments: list[Assignment], at: datetime) -> int | None:
    """As :func:`carewatch.devices.repository.patient_for_device_at`: the latest assignment holding ``at``."""
    holding = [a for a in assignments if a.start_at <= at and (a.end_at is None or a.end_at > at)]
    return max(holding, key=lambda a: a.start_at).patient_id if holding else None


def assignment_pieces(assignments: list[Assignment], start_at: datetime, end_at: datetime) -> list[Piece]:
    """``[start_at, end_at)`` cut where the board changed hands: ``(start, end, patient)`` pieces in order.

    Each piece belongs to the patient wearing the board at its start (None:
    nobody); neighbouring pieces of the same patient are merged, so a cell
    without a change of hands is one piece.
    """
    bounds = sorted(
        {start_at, end_at}
        | {t for a in assignments for t in (a.start_at, a.end_at) if t is not None and start_at < t < end_at}
    )
    out: list[Piece] = []
    for a, b in itertools.pairwise(bounds):
        pid = patient_at(assignments, a)
        if out and out[-1][2] == pid:
            out[-1] = (out[-1][0], b, pid)
        else:
            out.append((a, b, pid))
    return out


@dataclass(frozen=True, slots=True)
class PlanChunk:
    """An unanalysed chunk of frames, as the planner sees it."""

    device_id: int
    start_at: datetime
    end_at: datetime
    received_at: datetime
    chunk_id: int


@dataclass(frozen=True, slots=True)
class PlanWindow:
    """An existing window, as the planner sees it."""

    id: int
    device_id: int
    start_at: datetime
    end_at: datetime
    status: str
    analysed_at: datetime | None
    latest_received_at: datetime
    patient_id: int | None
    chunks_seen: int | None


@dataclass
class Cells:
    """What a set of chunks touches on the window grid (cells cut where the board changed hands)."""

    latest: dict[WindowKey, datetime] = field(default_factory=dict)
    """Windows the chunks lie in: the newest ``received_at`` among them."""
    near: dict[WindowKey, datetime] = field(default_factory=dict)
    """Windows whose context (``context_s`` either side) the chunks lie in, but not their range."""
    spans: dict[WindowKey, tuple[datetime, int | None]] = field(default_factory=dict)
    """Window start -> (end, patient wearing the board)."""
    own_starts: dict[WindowKey, list[int]] = field(default_factory=dict)
    """Windows chunks start in: those chunks' ids."""
    windows_of: dict[int, list[WindowKey]] = field(default_factory=dict)
    """Chunk id -> the windows it lies in (range or context)."""

    def keys(self) -> list[WindowKey]:
        return list(set(self.latest) | set(self.near))


def _keep_newest(table: dict[WindowKey, datetime], key: WindowKey, received_at: datetime) -> None:
    if key not in table or table[key] < received_at:
        table[key] = received_at


def cells_of(
    chunks: Iterable[PlanChunk], assignments: Mapping[int, list[Assignment]], *, window_s: float, context_s: float
) -> Cells:
    """The windows ``chunks`` lie in or near, on the grid of ``window_s`` cut at ``assignments``."""
    step = timedelta(seconds=window_s)
    context = timedelta(seconds=context_s)
    eps = timedelta(microseconds=1)
    pieces_of: dict[WindowKey, list[Piece]] = {}
    cells = Cells()
    for c in chunks:
        w = floor_time(c.start_at - context, window_s)
        last = floor_time(c.end_at - eps + context, window_s)
        while w <= last:
            if (c.device_id, w) not in pieces_of:
                pieces_of[(c.device_id, w)] = assignment_pieces(assignments.get(c.device_id, []), w, w + step)
            for a, b, pid in pieces_of[(c.device_id, w)]:
                key = (c.device_id, a)
                if a < c.end_at and b > c.start_at:
                    _keep_newest(cells.latest, key, c.received_at)
                    if a <= c.start_at < b:
                        cells.own_starts.setdefault(key, []).append(c.chunk_id)
                elif c.start_at < b + context and c.end_at > a - context:
                    _keep_newest(cells.near, key, c.received_at)
                else:
                    continue
                cells.spans[key] = (b, pid)
                cells.windows_of.setdefault(c.chunk_id, []).append(key)
            w += step
    return cells


@dataclass(frozen=True, slots=True)
class Opening:
    """A window to insert, or to re-open because a chunk arrived after the newest one it has seen."""

    device_id: int
    start_at: datetime
    end_at: datetime
    patient_id: int | None
    ready_at: datetime
    latest_received_at: datetime


def openings(
    cells: Cells,
    existing: Mapping[WindowKey, PlanWindow],
    *,
    context_s: float,
    grace_s: float,
    reopen_delay_s: float,
    now: datetime,
) -> list[Opening]:
    """Windows with chunks newer than what they have seen; ready once their context has arrived.

    A window keeps the patient it was planned for (a change of hands re-plans
    through :func:`carewatch.windows.repository.requeue_windows`).
    """
    out = []
    for (device_id, w), received_at in cells.latest.items():
        old = existing.get((device_id, w))
        if old is not None and old.latest_received_at >= received_at:
            continue  # nothing new for this window
        end, pid = cells.spans[(device_id, w)]
        ready = max(end + timedelta(seconds=context_s + grace_s), now + timedelta(seconds=reopen_delay_s))
        out.append(Opening(device_id, w, end, old.patient_id if old is not None else pid, ready, received_at))
    return out


def stale_by_context(cells: Cells, existing: Mapping[WindowKey, PlanWindow]) -> list[int]:
    """Ids of done windows whose context range gained a chunk received after their analysis."""
    return [
        old.id
        for key, received_at in cells.near.items()
        if key not in cells.latest
        and (old := existing.get(key)) is not None
        and old.status == WindowStatus.DONE
        and old.analysed_at is not None
        and old.analysed_at < received_at
    ]


def planned_chunks(
    cells: Cells, existing: Mapping[WindowKey, PlanWindow], read: Mapping[int, datetime]
) -> dict[int, datetime]:
    """The chunks of ``read`` a pass may report as planned: none touching a running window.

    A window running now may have read its frames before such a chunk
    committed; only once it has finished can a later pass tell.
    """
    running = {key for key, old in existing.items() if old.status == WindowStatus.RUNNING}
    return {c: at for c, at in read.items() if not running.intersection(cells.windows_of.get(c, ()))}
