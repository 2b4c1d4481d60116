"""Tables of the worker: heartbeats and leased periodic tasks."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Integer,
    String,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.store.models import Base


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
