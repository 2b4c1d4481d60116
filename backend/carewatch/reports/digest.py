"""A relative's digest of a patient: today, last night, the week and today's alerts in plain words.

Relatives asked for what happened, not for numbers they cannot judge: minutes
walked against the patient's own usual, whether the night was calm, and for
each alert what the care staff did about it.
"""

from __future__ import annotations

from datetime import datetime, time, timedelta
from zoneinfo import ZoneInfo

import numpy as np
from sqlalchemy.orm import Session

from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import wording
from carewatch.alerts.enums import AlertStatus, Audience
from carewatch.patients.models import Patient
from carewatch.reports.schemas import DigestAlertOut, DigestDayOut, DigestOut
from carewatch.results import repository as results_repo

CALM_NIGHT_MIN = 10.0
"""Up and about for less than this at night reads as a calm night (a trip to the toilet is a few minutes)."""


def _after(start: datetime, end: datetime) -> str:
    minutes = max(0, round((end - start).total_seconds() / 60))
    return "at once" if minutes == 0 else f"{minutes} minute{'' if minutes == 1 else 's'} later"


def _done(status: str, created_at: datetime, acknowledged_at: datetime | None, resolved_at: datetime | None) -> str:
    if status == AlertStatus.RESOLVED and resolved_at is not None:
        return f"The care staff dealt with it {_after(created_at, resolved_at)}."
    if acknowledged_at is not None:
        return f"A nurse took it on {_after(created_at, acknowledged_at)}."
    return "The care staff have been alerted."


def digest(session: Session, *, patient: Patient, now: datetime) -> DigestOut:
    """The digest of ``patient`` as of ``now`` (the patient's today and the six days before)."""
    zone = ZoneInfo(patient.timezone)
    today = now.astimezone(zone).date()
    first = today - timedelta(days=6)
    rows = {r.day: r for r in results_repo.daily(session, patient.id, first.isoformat(), today.isoformat())}
    week = [
        DigestDayOut(
            day=d,
            active_min=round(rows[d.isoformat()].active_min),
            night_active_min=round(rows[d.isoformat()].night_active_min),
        )
        if d.isoformat() in rows
        else DigestDayOut(day=d, active_min=0.0, night_active_min=0.0)
        for d in (first + timedelta(days=i) for i in range(7))
    ]
    name = patient.display_name.split()[0] if patient.display_name.strip() else patient.display_name
    sentences = []
    if today.isoformat() not in rows:
        sentences.append(f"Nothing has been recorded for {name} today yet.")
    else:
        walked = rows[today.isoformat()].active_min
        usual = [d.active_min for d in week[:-1] if d.day.isoformat() in rows]
        said = f"Today {name} has been on the move for {walked:.0f} minute{'' if round(walked) == 1 else 's'}"
        if len(usual) >= 3:
            lo, hi = np.percentile(usual, [25, 75])
            said += f" (on most days this week {lo:.0f}–{hi:.0f})"
        sentences.append(said + ".")
    night = rows.get(today.isoformat())
    if night is not None:
        if night.night_active_min < CALM_NIGHT_MIN:
            sentences.append("Last night was calm.")
        else:
            sentences.append(f"{name} was up and about for {night.night_active_min:.0f} minutes last night.")
    start = datetime.combine(today, time(), zone)
    alerts = [
        DigestAlertOut(
            headline=wording.headline(
                kind=a.kind, start_at=a.start_at, patient_name=patient.display_name, room="", timezone=patient.timezone
            ),
            what_was_done=_done(a.status, a.created_at, a.acknowledged_at, a.resolved_at),
        )
        for a in sorted(
            alerts_repo.alerts_page(
                session,
                [patient.id],
                status=None,
                kind=None,
                severity=None,
                audience=Audience.RELATIVES,
                since=start,
                until=None,
                limit=100,
                before_id=None,
            ),
            key=lambda a: a.start_at,
        )
    ]
    count = len(alerts)
    sentences.append("No alerts today." if count == 0 else f"{count} alert{'' if count == 1 else 's'} today.")
    return DigestOut(sentences=sentences, week=week, alerts=alerts)
