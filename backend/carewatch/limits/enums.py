"""Kinds and scopes of the rate limits."""

from __future__ import annotations

from enum import StrEnum


class LimitKind(StrEnum):
    """What is limited: each costs the site more than an ordinary request."""

    REPORT_PDF = "report_pdf"
    """A clinical report printed by Chromium (seconds of CPU, up to a minute)."""
    WEBHOOK_TEST = "webhook_test"
    """A test message sent to an endpoint outside (someone else's server, inbox or phone)."""


class LimitScope(StrEnum):
    """Whose uses are counted together."""

    USER = "user"
    PATIENT = "patient"
