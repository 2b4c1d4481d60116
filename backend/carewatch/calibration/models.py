"""Tables of the calibration domain: calibration versions and guided sessions."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    ForeignKey,
    Index,
    Integer,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from carewatch.calibration.enums import SessionStatus
from carewatch.store.models import Base, utcnow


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


class CalibrationSession(Base):
    """The guided six-position procedure of one board: captures so far and the fit.

    ``captures`` maps an orientation (``+x`` …) to the capture statistics
    (``StillCapture.to_json()`` plus where it came from); ``status`` is
    ``open`` → ``fitted`` (a calibration version was written) or ``discarded``.
    """

    __tablename__ = "calibration_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    device_id: Mapped[int] = mapped_column(ForeignKey("devices.id", ondelete="CASCADE"), index=True)
    status: Mapped[str] = mapped_column(String(16), default=SessionStatus.OPEN)
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    captures: Mapped[dict[str, Any]]
    result: Mapped[dict[str, Any] | None]
    calibration_id: Mapped[int | None] = mapped_column(ForeignKey("calibrations.id", ondelete="SET NULL"))
