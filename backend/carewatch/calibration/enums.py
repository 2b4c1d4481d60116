"""Statuses of the calibration domain."""

from __future__ import annotations

from enum import StrEnum


class SessionStatus(StrEnum):
    """A guided calibration session: ``open`` while poses are captured, then ``fitted`` or ``discarded``."""

    OPEN = "open"
    FITTED = "fitted"
    DISCARDED = "discarded"
