"""Statuses of the patients domain."""

from __future__ import annotations

from enum import StrEnum


class LiveState(StrEnum):
    """What a patient's overview tile shows: the movement of the newest analysed window, or why there is none."""

    MOVING = "moving"
    STILL = "still"
    NO_SIGNAL = "no_signal"
    """Frames are overdue by more than the radio's normal gaps (seconds): what the board last said is not now."""
    NO_DATA = "no_data"
    """The patient's boards have been silent longer than the offline threshold (never shown as still)."""
    NO_DEVICE = "no_device"
    UNKNOWN = "unknown"
    """Frames arrive but no analysed window tells the state yet."""
