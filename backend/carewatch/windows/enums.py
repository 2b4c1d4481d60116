"""Statuses of the analysis windows."""

from __future__ import annotations

from enum import StrEnum


class WindowStatus(StrEnum):
    """A window waits (``pending``), is leased by a worker (``running``) and ends ``done`` (results
    stored), ``skipped`` (no patient wore the board) or ``failed`` (out of retries)."""

    PENDING = "pending"
    RUNNING = "running"
    DONE = "done"
    SKIPPED = "skipped"
    FAILED = "failed"


FINISHED = (WindowStatus.DONE, WindowStatus.SKIPPED)
"""Windows whose analysis is over and that new frames re-open."""
