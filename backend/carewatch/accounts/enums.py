"""Roles of the accounts domain."""

from __future__ import annotations

from enum import StrEnum


class Role(StrEnum):
    """What a user may do: admins manage, nurses care for every patient, relatives see their own."""

    ADMIN = "admin"
    NURSE = "nurse"
    RELATIVE = "relative"


STAFF = (Role.ADMIN, Role.NURSE)
