"""SQL the API reads results with: live status of patients, speed history,
bouts, events, daily summaries, and the counters behind ``/metrics``.

Reads the worker's tables (issue 4); few queries per request, grouped over
all patients asked for (the patient list costs the same five queries for
one patient or a hundred).
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from carewatch.store.alert_models import Alert, WebhookDelivery, WebhookSubscription
from carewatch.store.analysis_models import AnalysisWindow, Bout, DailySummary, DetectedEvent, WindowResult, WorkerHeartbeat
from carewatch.store.models import Device, DeviceAssignment, FrameChunk


def current_devices(session: Session, patient_ids: list[int]) -> dict[int, list[tuple[int, str, datetime | None]]]:
    """Per patient: ``(device_id, serial, last_frame_at)`` of the boards they wear now."""
    out: dict[int, list] = {}
    rows = session.execute(
        select(DeviceAssignment.patient_id, Device.id, Device.serial_number, Device.last_frame_at)
        .join(Device, Device.id == DeviceAssignment.device_id)
        .where(DeviceAssignment.end_at.is_(None), DeviceAssignment.patient_id.in_(patient_ids)))
    for pid, did, serial, last in rows:
        out.setdefault(pid, []).append((did, serial, last))
    return out


def open_alert_counts(session: Session, patient_ids: list[int]) -> dict[int, dict[str, int]]:
    """Per patient and severity: alerts not resolved yet."""
    out: dict[int, dict[str, int]] = {}
    rows = session.execute(
        select(Alert.patient_id, Alert.severity, func.count())
        .where(Alert.patient_id.in_(patient_ids), Alert.status != "resolved")
        .group_by(Alert.patient_id, Alert.severity))
    for pid, sev, n in rows:
        out.setdefault(pid, {})[sev] = int(n)
    return out


def summaries_of_days(session: Session, days: dict[int, str]) -> dict[int, DailySummary]:
    """The summary of ``days[patient_id]`` for each patient that has one."""
    if not days:
        return {}
    rows = session.scalars(select(DailySummary).where(DailySummary.patient_id.in_(list(days)),
                                                      DailySummary.day.in_(set(days.values()))))
    return {r.patient_id: r for r in rows if days.get(r.patient_id) == r.day}


def latest_results(session: Session, patient_ids: list[int]) -> dict[int, tuple[datetime, list]]:
    """Per patient: start and 1 Hz speed of the newest analysed window."""
    newest = (select(WindowResult.patient_id, func.max(WindowResult.start_at).label("start_at"))
              .where(WindowResult.patient_id.in_(patient_ids)).group_by(WindowResult.patient_id).subquery())
    rows = session.execute(
        select(WindowResult.patient_id, WindowResult.start_at, WindowResult.speed_1hz_mps)
        .join(newest, (newest.c.patient_id == WindowResult.patient_id) & (newest.c.start_at == WindowResult.start_at)))
    return {pid: (start, speed) for pid, start, speed in rows}


def speed_seconds(session: Session, patient_id: int, start_at: datetime, end_at: datetime
                  ) -> list[tuple[datetime, list]]:
    """``(window start, 1 Hz speeds)`` of the patient's windows overlapping the range, in time order."""
    return [tuple(r) for r in session.execute(
        select(WindowResult.start_at, WindowResult.speed_1hz_mps)
        .join(AnalysisWindow, AnalysisWindow.id == WindowResult.window_id)
        .where(WindowResult.patient_id == patient_id, WindowResult.start_at < end_at,
               AnalysisWindow.end_at > start_at)
        .order_by(WindowResult.start_at))]


def speed_minutes(session: Session, patient_id: int, start_at: datetime, end_at: datetime) -> list[dict]:
    """Per-minute statistics (dicts with ``t`` epoch s) of the windows overlapping the range."""
    out: list[dict] = []
    for (minutes,) in session.execute(
        select(WindowResult.minutes)
        .join(AnalysisWindow, AnalysisWindow.id == WindowResult.window_id)
        .where(WindowResult.patient_id == patient_id, WindowResult.start_at < end_at,
               AnalysisWindow.end_at > start_at)
        .order_by(WindowResult.start_at)):
        out.extend(minutes)
    return out


def bouts(session: Session, patient_id: int, start_at: datetime, end_at: datetime, *, limit: int) -> list[Bout]:
    return list(session.scalars(select(Bout).where(Bout.patient_id == patient_id, Bout.start_at >= start_at,
                                                   Bout.start_at < end_at).order_by(Bout.start_at).limit(limit)))


def events(session: Session, patient_id: int, start_at: datetime, end_at: datetime, *, limit: int
           ) -> list[DetectedEvent]:
    return list(session.scalars(select(DetectedEvent).where(
        DetectedEvent.patient_id == patient_id, DetectedEvent.at >= start_at, DetectedEvent.at < end_at)
        .order_by(DetectedEvent.at).limit(limit)))


def daily(session: Session, patient_id: int, first_day: str, last_day: str) -> list[DailySummary]:
    return list(session.scalars(select(DailySummary).where(
        DailySummary.patient_id == patient_id, DailySummary.day >= first_day, DailySummary.day <= last_day)
        .order_by(DailySummary.day)))


# --- readiness and metrics -------------------------------------------------------------------


def newest_heartbeat(session: Session) -> datetime | None:
    return session.scalar(select(func.max(WorkerHeartbeat.beat_at)))


def metric_counts(session: Session, since: datetime) -> dict:
    """Counters for ``/metrics``: frames ingested since ``since``, window backlog, alerts, webhook failures."""
    frames = session.scalar(select(func.coalesce(func.sum(FrameChunk.end_seq - FrameChunk.start_seq), 0))
                            .where(FrameChunk.received_at >= since))
    windows = dict(session.execute(select(AnalysisWindow.status, func.count()).group_by(AnalysisWindow.status)).all())
    alerts = [tuple(r) for r in session.execute(
        select(Alert.kind, Alert.severity, Alert.status, func.count()).group_by(Alert.kind, Alert.severity, Alert.status))]
    deliveries = dict(session.execute(select(WebhookDelivery.status, func.count())
                                      .group_by(WebhookDelivery.status)).all())
    disabled = session.scalar(select(func.count()).select_from(WebhookSubscription)
                              .where(WebhookSubscription.disabled_at.is_not(None)))
    return {"frames_recent": int(frames or 0), "windows": {k: int(v) for k, v in windows.items()},
            "alerts": alerts, "deliveries": {k: int(v) for k, v in deliveries.items()},
            "subscriptions_disabled": int(disabled or 0)}


def get_alert(session: Session, alert_id: int) -> Alert | None:
    return session.get(Alert, alert_id)


def alerts_page(session: Session, patient_ids: list[int] | None, *, status: str | None, kind: str | None,
                severity: str | None, audience: str | None, since: datetime | None, until: datetime | None,
                limit: int, before_id: int | None) -> list[Alert]:
    """Alerts newest first, filtered; ``patient_ids`` None means every patient."""
    q = select(Alert)
    if patient_ids is not None:
        q = q.where(Alert.patient_id.in_(patient_ids))
    for col, value in ((Alert.status, status), (Alert.kind, kind), (Alert.severity, severity),
                       (Alert.audience, audience)):
        if value is not None:
            q = q.where(col == value)
    if since is not None:
        q = q.where(Alert.end_at >= since)
    if until is not None:
        q = q.where(Alert.start_at < until)
    if before_id is not None:
        q = q.where(Alert.id < before_id)
    return list(session.scalars(q.order_by(Alert.id.desc()).limit(limit)))


def snoozes_of(session: Session, patient_id: int, now: datetime):
    from carewatch.store.alert_models import AlertSnooze

    return list(session.scalars(select(AlertSnooze).where(AlertSnooze.patient_id == patient_id,
                                                          AlertSnooze.until > now).order_by(AlertSnooze.until)))


# --- seeding (benchmarks, tests, demo) -------------------------------------------------------


def seed_analysed_windows(session: Session, windows: list[dict], results_rows: list[dict], bouts_rows: list[dict]
                          ) -> None:
    """Insert finished windows with their results and bouts in bulk (no pipeline run).

    ``windows`` are ``AnalysisWindow`` column dicts with an explicit ``id``;
    results and bouts refer to them by ``window_id``.
    """
    from sqlalchemy import insert

    session.execute(insert(AnalysisWindow), windows)
    session.execute(insert(WindowResult), results_rows)
    if bouts_rows:
        session.execute(insert(Bout), bouts_rows)


def next_window_id(session: Session) -> int:
    return int(session.scalar(select(func.coalesce(func.max(AnalysisWindow.id), 0))) or 0) + 1
