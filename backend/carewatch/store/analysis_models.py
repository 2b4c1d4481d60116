"""Tables of the worker: analysis windows, their results, daily summaries.

A window is ``[start_at, end_at)`` of one board (default 10 minutes on a
UTC grid).  ``revision`` counts the chunk arrivals seen by the planner;
a claim records it, and a finished analysis only closes the window when no
newer chunk arrived meanwhile.  Results are one row per window (replaced on
re-analysis), bouts and events are child rows deleted and re-inserted.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.store.models import Base, FrameChunk, utcnow

WINDOW_STATUSES = ("pending", "running", "done", "skipped", "failed")

# The planner looks for chunks no finished window has covered yet.
Index(
    "ix_frame_chunks_unanalysed",
    FrameChunk.device_id,
    FrameChunk.start_at,
    postgresql_where=FrameChunk.analysed_at.is_(None),
    sqlite_where=FrameChunk.analysed_at.is_(None),
)


class AnalysisWindow(Base):
    """One board's frames over ``[start_at, end_at)`` and the state of its analysis."""

    __tablename__ = "analysis_windows"
    __table_args__ = (
        UniqueConstraint("device_id", "start_at", name="uq_analysis_windows_device_start"),
        Index("ix_analysis_windows_claim", "status", "ready_at"),
        Index("ix_analysis_windows_patient_start", "patient_id", "start_at"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    patient_id: Mapped[int | None] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    start_at: Mapped[datetime]
    end_at: Mapped[datetime]
    status: Mapped[str] = mapped_column(String(16), default="pending")
    ready_at: Mapped[datetime]
    revision: Mapped[int] = mapped_column(Integer, default=1)
    latest_received_at: Mapped[datetime]
    claimed_revision: Mapped[int | None] = mapped_column(Integer)
    lease_owner: Mapped[str | None] = mapped_column(String(64))
    lease_token: Mapped[str | None] = mapped_column(String(32))
    lease_expires_at: Mapped[datetime | None]
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    completed_runs: Mapped[int] = mapped_column(Integer, default=0)
    analysed_at: Mapped[datetime | None]
    error: Mapped[str | None] = mapped_column(String(500))
    # Chunks the last analysis read (its range with context): more there now = one committed after it.
    chunks_seen: Mapped[int | None] = mapped_column(Integer)


class WindowResult(Base):
    """What the pipeline found in one window (one row per window).

    ``speed_1hz_mps`` has one value per second of the window (null where no
    frames); ``minutes`` one dict per minute (``moving_s``, ``still_s``,
    ``distance_m``, ``mean_speed_mps``, ``max_speed_mps``).  The totals feed
    the daily summary of ``local_day`` (the patient's calendar day).
    """

    __tablename__ = "window_results"
    __table_args__ = (Index("ix_window_results_patient_day", "patient_id", "local_day"),)

    window_id: Mapped[int] = mapped_column(ForeignKey("analysis_windows.id", ondelete="CASCADE"), primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    start_at: Mapped[datetime]
    local_day: Mapped[str] = mapped_column(String(10))
    local_hour: Mapped[int] = mapped_column(Integer)
    frames: Mapped[int] = mapped_column(BigInteger)
    covered_s: Mapped[float] = mapped_column(Float)
    active_s: Mapped[float] = mapped_column(Float)
    still_s: Mapped[float] = mapped_column(Float)
    distance_m: Mapped[float] = mapped_column(Float)
    n_bouts: Mapped[int] = mapped_column(Integer)
    night_active_s: Mapped[float] = mapped_column(Float)
    pattern_s: Mapped[dict[str, Any]]
    speed_1hz_mps: Mapped[list[Any]] = mapped_column(JSON)
    minutes: Mapped[list[Any]] = mapped_column(JSON)
    noise: Mapped[dict[str, Any]]
    still_gravity: Mapped[dict[str, Any]]
    pattern: Mapped[dict[str, Any]]
    worker: Mapped[str] = mapped_column(String(64))
    analysed_at: Mapped[datetime] = mapped_column(default=utcnow)


class Bout(Base):
    """A bout of movement that started inside its window."""

    __tablename__ = "bouts"
    __table_args__ = (Index("ix_bouts_patient_start", "patient_id", "start_at"),)

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    window_id: Mapped[int] = mapped_column(ForeignKey("analysis_windows.id", ondelete="CASCADE"), index=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    start_at: Mapped[datetime]
    end_at: Mapped[datetime]
    mean_speed_mps: Mapped[float] = mapped_column(Float)
    distance_m: Mapped[float] = mapped_column(Float)
    pattern: Mapped[str] = mapped_column(String(16))
    confidence: Mapped[float] = mapped_column(Float)
    path: Mapped[dict[str, Any]]


class DetectedEvent(Base):
    """An event (a fall) the pipeline found in a window."""

    __tablename__ = "detected_events"
    __table_args__ = (Index("ix_detected_events_patient_at", "patient_id", "at"),)

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    window_id: Mapped[int] = mapped_column(ForeignKey("analysis_windows.id", ondelete="CASCADE"), index=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    at: Mapped[datetime]
    details: Mapped[dict[str, Any]]


class DailySummary(Base):
    """Per patient and calendar day (patient time zone), summed over the day's windows.

    Kept up to date incrementally: each write adds the new window results and
    subtracts the ones they replace (``store.analysis.update_daily``).
    """

    __tablename__ = "daily_summaries"
    __table_args__ = (UniqueConstraint("patient_id", "day", name="uq_daily_summaries_patient_day"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"))
    day: Mapped[str] = mapped_column(String(10))
    active_min: Mapped[float] = mapped_column(Float)
    still_min: Mapped[float] = mapped_column(Float)
    covered_min: Mapped[float] = mapped_column(Float)
    n_bouts: Mapped[int] = mapped_column(Integer)
    distance_m: Mapped[float] = mapped_column(Float)
    night_active_min: Mapped[float] = mapped_column(Float)
    pattern_min: Mapped[dict[str, Any]]
    # Unrounded seconds per travel pattern (``pattern_min`` rounds them): the running sum that lets the worker
    # add a window's results and subtract the replaced ones; null (older rows) = recompute the day once.
    pattern_s: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class PatientRules(Base):
    """Per-patient overrides of the rule thresholds (see ``behaviour.rules.Thresholds``)."""

    __tablename__ = "patient_rules"

    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), primary_key=True)
    thresholds: Mapped[dict[str, Any]]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class FallScan(Base):
    """Fast fall path cursor: impacts of a board before ``scanned_until`` are judged."""

    __tablename__ = "fall_scans"

    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"), primary_key=True)
    scanned_until: Mapped[datetime]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class WorkerHeartbeat(Base):
    """A worker process: who, where, and when it last reported."""

    __tablename__ = "worker_heartbeats"

    worker_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    hostname: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime]
    beat_at: Mapped[datetime]
    windows_done: Mapped[int] = mapped_column(BigInteger, default=0)
    falls_found: Mapped[int] = mapped_column(BigInteger, default=0)
    deliveries_done: Mapped[int] = mapped_column(BigInteger, default=0)


class WorkerTask(Base):
    """A periodic task of the workers (``purge``): when it last completed, and who runs it now.

    A worker takes the task with a conditional update (due, and no live
    lease), so among any number of workers one runs it per period; a worker
    that dies mid-task leaves a lease that expires.
    """

    __tablename__ = "worker_tasks"

    name: Mapped[str] = mapped_column(String(32), primary_key=True)
    last_run_at: Mapped[datetime | None]
    lease_owner: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[datetime | None]
    last_result: Mapped[dict[str, Any] | None] = mapped_column(JSON)
