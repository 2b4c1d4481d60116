"""Factories of the suite: a row of each domain with sensible defaults, every field overridable.

Each takes a :class:`carewatch.store.db.Database`, writes in its own
transaction and returns the id (or the typed value) of what it made, so a test
states only what matters to it: ``patient(db, timezone="Europe/London")``.
"""

from __future__ import annotations

import itertools
from datetime import UTC, datetime, timedelta

from carewatch.alerts import repository as alerts_repo
from carewatch.alerts.enums import AlertKind, Severity
from carewatch.behaviour.rules import Candidate
from carewatch.devices import repository as devices_repo
from carewatch.patients import repository as patients_repo
from carewatch.store.db import Database

T0 = datetime(2026, 12, 1, 10, 0, tzinfo=UTC)
_serials = itertools.count(1)


def patient(db: Database, name: str = "Ada Lovelace", *, timezone: str = "UTC", room: str | None = None) -> int:
    with db.write() as s:
        pid = patients_repo.create_patient(s, name, timezone=timezone).id
        if room is not None:
            patients_repo.set_profile(s, pid, room=room, notes=None)
    return pid


def board(
    db: Database,
    *,
    worn_by: int | None = None,
    since: datetime = T0 - timedelta(hours=1),
    radio_id: int | None = None,
    n_sensors: int = 2,
    separation_m: float = 0.1,
) -> int:
    """A registered board, worn by ``worn_by`` from ``since`` when given."""
    n = next(_serials)
    with db.write() as s:
        device = devices_repo.register_device(
            s,
            serial_number=f"CW-F{n:04d}",
            radio_id=radio_id if radio_id is not None else 0xF000 + n,
            n_sensors=n_sensors,
            separation_m=separation_m if n_sensors == 2 else None,
        )
        if worn_by is not None:
            devices_repo.assign_device(s, device.id, worn_by, since)
    return device.id


def candidate(
    kind: AlertKind = AlertKind.FALL,
    *,
    severity: Severity | None = None,
    start_at: datetime = T0,
    duration_s: float = 0.0,
    summary: str | None = None,
    evidence: dict | None = None,
    merge_gap_s: float = 0.0,
) -> Candidate:
    """What a rule would raise; a fall is critical, every other kind a warning unless told."""
    default = Severity.CRITICAL if kind == AlertKind.FALL else Severity.WARNING
    return Candidate(
        kind,
        severity or default,
        start_at,
        start_at + timedelta(seconds=duration_s),
        summary or kind.replace("_", " ").capitalize(),
        evidence or {},
        merge_gap_s=merge_gap_s,
    )


def alert(db: Database, patient_id: int, kind: AlertKind = AlertKind.FALL, **fields) -> int:
    """An open alert of ``patient_id`` (fields as :func:`candidate`)."""
    with db.write() as s:
        row, _ = alerts_repo.raise_alert(s, patient_id, candidate(kind, **fields))
        return row.id
