"""Every query of the limits domain.  Functions take an open session and never commit."""

from __future__ import annotations

import hashlib
from datetime import datetime

from sqlalchemy import delete, select, text
from sqlalchemy.orm import Session

from carewatch.limits.models import RateHit


def lock_bucket(session: Session, bucket: str) -> None:
    """Serialise the uses of ``bucket`` until the transaction ends, so that concurrent requests cannot all
    pass a limit before any is recorded.  PostgreSQL: a transaction-level advisory lock; SQLite: nothing to do
    (write transactions start with ``BEGIN IMMEDIATE``)."""
    if session.get_bind().dialect.name != "postgresql":
        return
    key = int.from_bytes(hashlib.sha256(b"rate:" + bucket.encode()).digest()[:8], "big", signed=True)
    session.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": key})


def forget_until(session: Session, bucket: str, until: datetime) -> None:
    session.execute(delete(RateHit).where(RateHit.bucket == bucket, RateHit.at <= until))


def hits_after(session: Session, bucket: str, after: datetime) -> list[datetime]:
    """When ``bucket`` was used after ``after``, oldest first."""
    return list(
        session.scalars(select(RateHit.at).where(RateHit.bucket == bucket, RateHit.at > after).order_by(RateHit.at))
    )


def add_hit(session: Session, bucket: str, at: datetime) -> None:
    session.add(RateHit(bucket=bucket, at=at))
