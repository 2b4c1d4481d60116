"""The storage data model (SQLAlchemy 2 typed mappings).

Times are timezone-aware UTC.  Sequence numbers are the gateway's unwrapped
64-bit ``seq`` (see ``docs/protocol.md``); a chunk covers the contiguous
range ``[start_seq, end_seq)`` and frame ``seq`` was sampled at
``start_at + (seq - start_seq) / sampling_hz``.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    SmallInteger,
    String,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UTCDateTime(TypeDecorator):
    """Timezone-aware UTC datetimes on every backend (SQLite keeps no zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime; use timezone-aware UTC")
        value = value.astimezone(timezone.utc)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value.astimezone(timezone.utc)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {datetime: UTCDateTime, dict[str, Any]: JSON}


class Patient(Base):
    __tablename__ = "patients"

    id: Mapped[int] = mapped_column(primary_key=True)
    display_name: Mapped[str] = mapped_column(String(200))
    timezone: Mapped[str] = mapped_column(String(64), default="UTC")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    archived_at: Mapped[datetime | None]


class Device(Base):
    """A board: its radio id, geometry and the ingest counters."""

    __tablename__ = "devices"
    __table_args__ = (
        CheckConstraint("n_sensors IN (1, 2)", name="n_sensors"),
        CheckConstraint("radio_id >= 0 AND radio_id < 4294967296", name="radio_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    serial_number: Mapped[str] = mapped_column(String(64), unique=True)
    radio_id: Mapped[int] = mapped_column(BigInteger, unique=True)
    n_sensors: Mapped[int] = mapped_column(SmallInteger, default=2)
    separation_m: Mapped[float | None] = mapped_column(Float)
    sampling_hz: Mapped[float] = mapped_column(Float, default=162.0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_seq: Mapped[int | None] = mapped_column(BigInteger)
    last_frame_at: Mapped[datetime | None]
    frames_stored: Mapped[int] = mapped_column(BigInteger, default=0)
    frames_duplicate: Mapped[int] = mapped_column(BigInteger, default=0)
    frames_rejected: Mapped[int] = mapped_column(BigInteger, default=0)
    crc_errors: Mapped[int] = mapped_column(BigInteger, default=0)

    @property
    def n_channels(self) -> int:
        return 3 * self.n_sensors


class DeviceAssignment(Base):
    """A board worn by a patient over ``[start_at, end_at)`` (open-ended when null)."""

    __tablename__ = "device_assignments"
    __table_args__ = (Index("ix_device_assignments_device_start", "device_id", "start_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    start_at: Mapped[datetime]
    end_at: Mapped[datetime | None]


class Calibration(Base):
    """Version ``version`` of a board's calibration, valid from ``effective_from``.

    ``document`` is the calibration JSON of ``carewatch.signal.types.Calibration``.
    """

    __tablename__ = "calibrations"
    __table_args__ = (
        UniqueConstraint("device_id", "version", name="uq_calibrations_device_version"),
        Index("ix_calibrations_device_effective", "device_id", "effective_from"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    effective_from: Mapped[datetime]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    document: Mapped[dict[str, Any]]
    quality: Mapped[dict[str, Any] | None]
    note: Mapped[str | None] = mapped_column(String(500))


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
