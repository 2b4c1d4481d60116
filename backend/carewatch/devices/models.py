"""Tables of the devices domain: boards and who wore them when."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    Float,
    ForeignKey,
    Index,
    SmallInteger,
    String,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.signal.boards import BoardKind, BoardSpec, board_spec
from carewatch.store.models import Base, utcnow


class Device(Base):
    """A board: its radio id, geometry and the ingest counters."""

    __tablename__ = "devices"
    __table_args__ = (
        CheckConstraint("n_sensors IN (1, 2)", name="n_sensors"),
        CheckConstraint("kind IN ('pair', 'single', 'imu')", name="kind"),
        CheckConstraint("radio_id >= 0 AND radio_id < 4294967296", name="radio_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    serial_number: Mapped[str] = mapped_column(String(64), unique=True)
    radio_id: Mapped[int] = mapped_column(BigInteger, unique=True)
    kind: Mapped[str] = mapped_column(String(16), default=BoardKind.PAIR.value)
    n_sensors: Mapped[int] = mapped_column(SmallInteger, default=2)
    """Accelerometers on the board (from ``kind``: the IMU board has one)."""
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
    def spec(self) -> BoardSpec:
        """What this kind of board measures (:mod:`carewatch.signal.boards`)."""
        return board_spec(self.kind)

    @property
    def n_channels(self) -> int:
        return self.spec.n_channels


class DeviceAssignment(Base):
    """A board worn by a patient over ``[start_at, end_at)`` (open-ended when null)."""

    __tablename__ = "device_assignments"
    __table_args__ = (Index("ix_device_assignments_device_start", "device_id", "start_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"))
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    start_at: Mapped[datetime]
    end_at: Mapped[datetime | None]
