"""Tables of the limits domain: one row per use that a rate limit counts."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import BigInteger, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.store.models import Base, utcnow


class RateHit(Base):
    """One use admitted under ``bucket`` (``report_pdf:user:17``) at ``at``; rows older than the limit's
    window are deleted as the bucket is used again."""

    __tablename__ = "rate_hits"
    __table_args__ = (Index("ix_rate_hits_bucket_at", "bucket", "at"),)

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    bucket: Mapped[str] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(default=utcnow)
