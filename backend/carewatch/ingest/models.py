"""Tables of the ingest domain: stored frame chunks, reception gaps and API keys."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    SmallInteger,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.store.models import Base, utcnow


class FrameChunk(Base):
    """Up to a few thousand consecutive frames of one board, compressed.

    ``end_at`` is the time just after the last frame; ``analysed_at`` is set
    by the worker and lets retention purge the raw frames.
    """

    __tablename__ = "frame_chunks"
    __table_args__ = (
        UniqueConstraint("device_id", "start_seq", name="uq_frame_chunks_device_start_seq"),
        Index("ix_frame_chunks_device_start_at", "device_id", "start_at"),
        Index("ix_frame_chunks_end_at", "end_at"),
        CheckConstraint("end_seq > start_seq", name="seq_range"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    start_seq: Mapped[int] = mapped_column(BigInteger)
    end_seq: Mapped[int] = mapped_column(BigInteger)
    start_at: Mapped[datetime]
    end_at: Mapped[datetime]
    sampling_hz: Mapped[float] = mapped_column(Float)
    n_channels: Mapped[int] = mapped_column(SmallInteger)
    encoding: Mapped[str] = mapped_column(String(8))
    data: Mapped[bytes] = mapped_column(LargeBinary)
    received_at: Mapped[datetime] = mapped_column(default=utcnow)
    analysed_at: Mapped[datetime | None]

    @property
    def n_frames(self) -> int:
        return self.end_seq - self.start_seq


class IngestGap(Base):
    """Frames ``[start_seq, end_seq)`` of a board that never arrived (between stored chunks)."""

    __tablename__ = "ingest_gaps"
    __table_args__ = (UniqueConstraint("device_id", "start_seq", name="uq_ingest_gaps_device_start_seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    start_seq: Mapped[int] = mapped_column(BigInteger)
    end_seq: Mapped[int] = mapped_column(BigInteger)
    start_at: Mapped[datetime]
    end_at: Mapped[datetime]
    detected_at: Mapped[datetime] = mapped_column(default=utcnow)

    @property
    def n_missing(self) -> int:
        return self.end_seq - self.start_seq


class ApiKey(Base):
    """An ingest credential: for one device, or for a gateway (any registered device).

    Only ``key_id`` (public) and an HMAC-SHA256 of the secret under the
    server pepper are stored.
    """

    __tablename__ = "api_keys"

    id: Mapped[int] = mapped_column(primary_key=True)
    key_id: Mapped[str] = mapped_column(String(32), unique=True)
    secret_hash: Mapped[str] = mapped_column(String(64))
    device_id: Mapped[int | None] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"), index=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None]
