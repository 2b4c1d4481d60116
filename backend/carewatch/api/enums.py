"""Enumerations of the API layer."""

from __future__ import annotations

from enum import StrEnum


class DocsAccess(StrEnum):
    """Who may read ``/openapi.json``, ``/docs`` and ``/redoc``."""

    ADMINS = "admins"
    PUBLIC = "public"
    OFF = "off"
