"""SQL of the worker: planning windows from new chunks, claiming them with a lease,
reading their frames, replacing their results, daily summaries, fast-fall
cursors and heartbeats.

Claims use ``SELECT … FOR UPDATE SKIP LOCKED`` (PostgreSQL: concurrent
workers never wait on or take the same row; SQLite ignores the clause and
serialises writers with ``BEGIN IMMEDIATE``).  Functions take an open
session and leave committing to the caller.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable
from datetime import datetime, timedelta, timezone
from typing import Any

import numpy as np
from sqlalchemy import case, delete, func, insert, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from carewatch.store import queries
from carewatch.store.analysis_models import (
    AnalysisWindow,
    Bout,
    DailySummary,
    DetectedEvent,
    FallScan,
    PatientRules,
    WindowResult,
    WorkerHeartbeat,
)
from carewatch.store.codec import decode_counts
from carewatch.store.models import Device, DeviceAssignment, FrameChunk, Patient, utcnow

EPOCH = datetime(1970, 1, 1, tzinfo=timezone.utc)


def _insert(session: Session, table):
    return (postgresql.insert if session.get_bind().dialect.name == "postgresql" else sqlite.insert)(table)


def floor_time(at: datetime, step_s: float) -> datetime:
    """``at`` rounded down to the UTC grid of ``step_s``."""
    return EPOCH + timedelta(seconds=(at - EPOCH).total_seconds() // step_s * step_s)


# --- windows ---------------------------------------------------------------------------------


def plan_windows(session: Session, *, window_s: float, context_s: float, grace_s: float, reopen_delay_s: float,
                 now: datetime) -> int:
    """Create or re-open the windows of every chunk no finished window has covered.

    A window is (re)opened only when a chunk arrived after the newest one it
    has seen (``latest_received_at``); its ``revision`` goes up so that an
    analysis already running on older frames does not close it.  Returns
    the number of windows inserted or re-opened.
    """
    rows = session.execute(
        select(FrameChunk.device_id, FrameChunk.start_at, FrameChunk.end_at, FrameChunk.received_at).where(
            FrameChunk.analysed_at.is_(None)
        )
    ).all()
    latest: dict[tuple[int, datetime], datetime] = {}
    step = timedelta(seconds=window_s)
    for device_id, start_at, end_at, received_at in rows:
        w = floor_time(start_at, window_s)
        last = end_at - timedelta(microseconds=1)
        while w <= last:
            key = (device_id, w)
            if key not in latest or latest[key] < received_at:
                latest[key] = received_at
            w += step
    if not latest:
        return 0
    values = []
    patient_cache: dict[tuple[int, datetime], int | None] = {}
    for (device_id, w), received_at in latest.items():
        if (device_id, w) not in patient_cache:
            patient_cache[(device_id, w)] = queries.patient_for_device_at(session, device_id, w)
        patient = patient_cache[(device_id, w)]
        values.append({
            "device_id": device_id, "patient_id": patient, "start_at": w, "end_at": w + step, "status": "pending",
            "ready_at": max(w + step + timedelta(seconds=context_s + grace_s), now + timedelta(seconds=reopen_delay_s)),
            "revision": 1, "latest_received_at": received_at, "attempts": 0, "completed_runs": 0,
        })
    stmt = _insert(session, AnalysisWindow).values(values)
    done = AnalysisWindow.status.in_(("done", "skipped"))
    stmt = stmt.on_conflict_do_update(
        index_elements=[AnalysisWindow.device_id, AnalysisWindow.start_at],
        set_={
            "revision": AnalysisWindow.revision + 1,
            "latest_received_at": stmt.excluded.latest_received_at,
            "status": case((done, "pending"), else_=AnalysisWindow.status),
            "ready_at": case((done, stmt.excluded.ready_at), else_=AnalysisWindow.ready_at),
        },
        where=AnalysisWindow.latest_received_at < stmt.excluded.latest_received_at,
    )
    return len(session.execute(stmt.returning(AnalysisWindow.id)).all())


def claim_window(session: Session, worker_id: str, lease_s: float, now: datetime) -> AnalysisWindow | None:
    """Lease the next ready window (or one whose lease expired) to ``worker_id``."""
    window = session.scalar(
        select(AnalysisWindow)
        .where(
            ((AnalysisWindow.status == "pending") & (AnalysisWindow.ready_at <= now))
            | ((AnalysisWindow.status == "running") & (AnalysisWindow.lease_expires_at < now))
        )
        .order_by(AnalysisWindow.ready_at, AnalysisWindow.id)
        .limit(1)
        .with_for_update(skip_locked=True)
    )
    if window is None:
        return None
    window.status, window.lease_owner, window.lease_token = "running", worker_id, uuid.uuid4().hex
    window.lease_expires_at = now + timedelta(seconds=lease_s)
    window.claimed_revision = window.revision
    window.attempts += 1
    session.flush()
    return window


def holding_lease(session: Session, window_id: int, token: str) -> AnalysisWindow | None:
    """The window, locked, if ``token`` still holds its lease."""
    window = session.scalars(select(AnalysisWindow).where(AnalysisWindow.id == window_id).with_for_update()).one()
    return window if window.status == "running" and window.lease_token == token else None


def load_window_frames(session: Session, device_id: int, start_at: datetime, end_at: datetime
                       ) -> tuple[queries.Frames, list[int]]:
    """Frames sampled in ``[start_at, end_at)`` and the ids of the chunks they came from."""
    seqs, times, counts, ids = [], [], [], []
    t0, t1 = start_at.timestamp(), end_at.timestamp()
    for chunk in queries.chunks_between(session, device_id, start_at, end_at):
        n = chunk.n_frames
        t = chunk.start_at.timestamp() + np.arange(n) / chunk.sampling_hz
        keep = (t >= t0) & (t < t1)
        ids.append(chunk.id)
        seqs.append(chunk.start_seq + np.arange(n)[keep])
        times.append(t[keep])
        counts.append(decode_counts(chunk.data, n, chunk.n_channels)[keep])
    if not seqs:
        return queries.Frames(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 6), np.int16)), []
    return queries.Frames(np.concatenate(seqs), np.concatenate(times), np.concatenate(counts)), ids


def replace_results(session: Session, window: AnalysisWindow, result: dict[str, Any], bouts: list[dict],
                    events: list[dict]) -> None:
    """Delete the window's earlier results and insert these (never duplicates)."""
    for table in (Bout, DetectedEvent, WindowResult):
        session.execute(delete(table).where(table.window_id == window.id))
    session.execute(insert(WindowResult), [{**result, "window_id": window.id, "patient_id": window.patient_id,
                                            "start_at": window.start_at}])
    if bouts:
        session.execute(insert(Bout), [{**b, "window_id": window.id, "patient_id": window.patient_id} for b in bouts])
    if events:
        session.execute(insert(DetectedEvent),
                        [{**e, "window_id": window.id, "patient_id": window.patient_id} for e in events])


def finish_window(session: Session, window: AnalysisWindow, chunk_ids: Iterable[int], now: datetime,
                  status: str = "done") -> None:
    """Close the window (or put it back if newer chunks came), mark its own chunks analysed."""
    ids = list(chunk_ids)
    if ids:
        session.execute(
            update(FrameChunk)
            .where(FrameChunk.id.in_(ids), FrameChunk.start_at >= window.start_at,
                   FrameChunk.start_at < window.end_at)
            .values(analysed_at=now)
        )
    window.status = status if window.revision == window.claimed_revision else "pending"
    window.completed_runs += 1
    window.analysed_at = now
    window.lease_owner = window.lease_token = window.lease_expires_at = None
    window.error = None


def lock_patient(session: Session, patient_id: int) -> Patient:
    return session.scalars(select(Patient).where(Patient.id == patient_id).with_for_update()).one()


def refresh_daily(session: Session, patient_id: int, day: str) -> DailySummary:
    """Recompute the day's summary from all its window results (call with the patient locked)."""
    row = session.execute(
        select(
            func.coalesce(func.sum(WindowResult.active_s), 0.0), func.coalesce(func.sum(WindowResult.still_s), 0.0),
            func.coalesce(func.sum(WindowResult.covered_s), 0.0), func.coalesce(func.sum(WindowResult.n_bouts), 0),
            func.coalesce(func.sum(WindowResult.distance_m), 0.0),
            func.coalesce(func.sum(WindowResult.night_active_s), 0.0),
        ).where(WindowResult.patient_id == patient_id, WindowResult.local_day == day)
    ).one()
    patterns: dict[str, float] = {}
    for (pattern_s,) in session.execute(select(WindowResult.pattern_s).where(
            WindowResult.patient_id == patient_id, WindowResult.local_day == day)):
        for k, v in pattern_s.items():
            patterns[k] = patterns.get(k, 0.0) + v / 60.0
    summary = session.scalar(select(DailySummary).where(DailySummary.patient_id == patient_id,
                                                        DailySummary.day == day))
    if summary is None:
        summary = DailySummary(patient_id=patient_id, day=day)
        session.add(summary)
    summary.active_min, summary.still_min, summary.covered_min = row[0] / 60, row[1] / 60, row[2] / 60
    summary.n_bouts, summary.distance_m, summary.night_active_min = int(row[3]), float(row[4]), row[5] / 60
    summary.pattern_min = {k: round(v, 2) for k, v in patterns.items()}
    summary.updated_at = utcnow()
    session.flush()
    return summary


def recent_bouts(session: Session, patient_id: int, since: datetime) -> list[dict]:
    rows = session.execute(select(Bout.start_at, Bout.end_at, Bout.pattern, Bout.distance_m).where(
        Bout.patient_id == patient_id, Bout.start_at >= since).order_by(Bout.start_at))
    return [{"start_at": a, "end_at": b, "pattern": p, "distance_m": d} for a, b, p, d in rows]


def recent_minutes(session: Session, patient_id: int, since: datetime) -> list[dict]:
    minutes: list[dict] = []
    for (m,) in session.execute(select(WindowResult.minutes).where(
            WindowResult.patient_id == patient_id, WindowResult.start_at >= since)):
        minutes.extend(m)
    return minutes


def window_activity(session: Session, patient_id: int, since: datetime, until: datetime
                    ) -> list[tuple[datetime, float, float]]:
    """``(start_at, active_s, covered_s)`` of the patient's windows in ``[since, until)``."""
    return [tuple(r) for r in session.execute(
        select(WindowResult.start_at, WindowResult.active_s, WindowResult.covered_s).where(
            WindowResult.patient_id == patient_id, WindowResult.start_at >= since, WindowResult.start_at < until))]


def thresholds_of(session: Session, patient_id: int) -> dict:
    return session.scalar(select(PatientRules.thresholds).where(PatientRules.patient_id == patient_id)) or {}


def set_thresholds(session: Session, patient_id: int, overrides: dict) -> None:
    row = session.get(PatientRules, patient_id)
    if row is None:
        session.add(PatientRules(patient_id=patient_id, thresholds=dict(overrides)))
    else:
        row.thresholds, row.updated_at = dict(overrides), utcnow()
    session.flush()


# --- fast fall path --------------------------------------------------------------------------


def ensure_fall_scans(session: Session, lookback_s: float) -> None:
    """A cursor for every board with frames and without one (starting ``lookback_s`` before its last frame)."""
    missing = session.execute(
        select(Device.id, Device.last_frame_at).where(
            Device.last_frame_at.is_not(None), ~Device.id.in_(select(FallScan.device_id)))
    ).all()
    if missing:
        stmt = _insert(session, FallScan).values(
            [{"device_id": d, "scanned_until": at - timedelta(seconds=lookback_s), "updated_at": utcnow()}
             for d, at in missing])
        session.execute(stmt.on_conflict_do_nothing(index_elements=[FallScan.device_id]))


def fall_scan_due(session: Session, required_after_s: float) -> list[int]:
    """Boards whose newest frame is far enough past their cursor to judge new impacts."""
    rows = session.execute(select(FallScan.device_id, FallScan.scanned_until, Device.last_frame_at).join(
        Device, Device.id == FallScan.device_id)).all()
    need = timedelta(seconds=required_after_s)
    return [d for d, until, last in rows if last is not None and last - need > until]


def lock_fall_scan(session: Session, device_id: int) -> FallScan | None:
    return session.scalar(select(FallScan).where(FallScan.device_id == device_id).with_for_update(skip_locked=True))


# --- assignments, heartbeats -----------------------------------------------------------------


def open_assignments(session: Session) -> list[tuple[int, int, str, datetime | None, datetime]]:
    """``(patient_id, device_id, serial, last_frame_at, assigned_since)`` of boards being worn now."""
    return [tuple(r) for r in session.execute(
        select(DeviceAssignment.patient_id, Device.id, Device.serial_number, Device.last_frame_at,
               DeviceAssignment.start_at)
        .join(Device, Device.id == DeviceAssignment.device_id)
        .join(Patient, Patient.id == DeviceAssignment.patient_id)
        .where(DeviceAssignment.end_at.is_(None), Patient.archived_at.is_(None)))]


def heartbeat(session: Session, worker_id: str, *, hostname: str, pid: int, started_at: datetime,
              counters: dict[str, int], now: datetime) -> None:
    row = session.get(WorkerHeartbeat, worker_id)
    if row is None:
        row = WorkerHeartbeat(worker_id=worker_id, hostname=hostname, pid=pid, started_at=started_at)
        session.add(row)
    row.beat_at = now
    row.windows_done = counters.get("windows", 0)
    row.falls_found = counters.get("falls", 0)
    row.deliveries_done = counters.get("deliveries", 0)
    session.flush()
