"""Queries of the worker's own bookkeeping: heartbeats and leased tasks.  Never commits."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import (
    CursorResult,
    func,
    select,
    update,
)
from sqlalchemy.orm import Session

from carewatch.store.db import upsert_statement
from carewatch.worker.models import WorkerHeartbeat, WorkerTask


def heartbeats_like(session: Session, prefix: str) -> int:
    """How many workers whose id starts with ``prefix`` have reported."""
    return session.execute(
        select(func.count()).select_from(WorkerHeartbeat).where(WorkerHeartbeat.worker_id.like(f"{prefix}%"))
    ).scalar_one()


def heartbeat(
    session: Session,
    worker_id: str,
    *,
    hostname: str,
    pid: int,
    started_at: datetime,
    counters: dict[str, int],
    now: datetime,
) -> None:
    row = session.get(WorkerHeartbeat, worker_id)
    if row is None:
        row = WorkerHeartbeat(worker_id=worker_id, hostname=hostname, pid=pid, started_at=started_at)
        session.add(row)
    row.beat_at = now
    row.windows_done = counters.get("windows", 0)
    row.falls_found = counters.get("falls", 0)
    row.deliveries_done = counters.get("deliveries", 0)
    session.flush()


def take_task(session: Session, name: str, owner: str, *, every_s: float, lease_s: float, now: datetime) -> bool:
    """Lease the task ``name`` to ``owner`` if it is due (never run, or last completed ``every_s`` ago)
    and nobody holds a live lease on it; one conditional update, so only one of many workers wins."""
    session.execute(
        upsert_statement(session, WorkerTask).values(name=name).on_conflict_do_nothing(index_elements=[WorkerTask.name])
    )
    return (
        session.execute(
            update(WorkerTask)
            .where(
                WorkerTask.name == name,
                (WorkerTask.last_run_at.is_(None)) | (WorkerTask.last_run_at <= now - timedelta(seconds=every_s)),
                (WorkerTask.lease_expires_at.is_(None)) | (WorkerTask.lease_expires_at < now),
            )
            .values(lease_owner=owner, lease_expires_at=now + timedelta(seconds=lease_s))
            .returning(WorkerTask.name)
            .execution_options(synchronize_session=False)
        ).first()
        is not None
    )


def renew_task(session: Session, name: str, owner: str, *, lease_s: float, now: datetime) -> bool:
    """Extend ``owner``'s lease of the task; False if it lost it."""
    result = session.execute(
        update(WorkerTask)
        .where(WorkerTask.name == name, WorkerTask.lease_owner == owner)
        .values(lease_expires_at=now + timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False)
    )
    return cast(CursorResult[Any], result).rowcount > 0


def finish_task(
    session: Session, name: str, owner: str, *, now: datetime, result: dict[str, Any] | None = None
) -> bool:
    """Record a completed run of the task and release ``owner``'s lease."""
    updated = session.execute(
        update(WorkerTask)
        .where(WorkerTask.name == name, WorkerTask.lease_owner == owner)
        .values(last_run_at=now, lease_owner=None, lease_expires_at=None, last_result=result)
        .execution_options(synchronize_session=False)
    )
    return cast(CursorResult[Any], updated).rowcount > 0


def release_task(session: Session, name: str, owner: str) -> None:
    """Give the task back without recording a run (it failed): the next worker may try at once."""
    session.execute(
        update(WorkerTask)
        .where(WorkerTask.name == name, WorkerTask.lease_owner == owner)
        .values(lease_owner=None, lease_expires_at=None)
        .execution_options(synchronize_session=False)
    )


def newest_heartbeat(session: Session) -> datetime | None:
    return session.scalar(select(func.max(WorkerHeartbeat.beat_at)))
