"""Formats and coverages of the reports domain."""

from __future__ import annotations

from enum import StrEnum


class ReportFormat(StrEnum):
    HTML = "html"
    PDF = "pdf"


class NightCoverage(StrEnum):
    """How much of a night (so far) the patient's boards observed."""

    FULL = "full"
    PARTIAL = "partial"
    NONE = "none"
