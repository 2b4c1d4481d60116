"""The clinical report of a patient over a period: what a nurse hands to a doctor.

Gait speed (the "sixth vital sign") is the median and quartiles of the day's
bout speeds; activity and night-time minutes and the minutes of each walking
pattern come from the daily summaries; alerts come with how long they waited
for a nurse; completeness is the hours the boards were observed.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from datetime import date, datetime, time, timedelta
from zoneinfo import ZoneInfo

import numpy as np
from sqlalchemy.orm import Session

from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import wording
from carewatch.alerts.enums import AlertKind, Audience
from carewatch.errors import InputError
from carewatch.patients import repository as patients_repo
from carewatch.patients.models import Patient
from carewatch.results import repository as results_repo

MAX_DAYS = 93
PATTERNS = ("direct", "pacing", "lapping", "random", "unknown")


@dataclass(frozen=True)
class GaitSpeed:
    median_mps: float
    p25_mps: float
    p75_mps: float
    bouts: int


@dataclass(frozen=True)
class ReportDay:
    day: date
    observed_h: float
    active_min: float
    night_active_min: float
    distance_m: float
    gait: GaitSpeed | None


@dataclass(frozen=True)
class ReportAlert:
    at: str  # local time with the zone
    event: str
    severity: str
    status: str
    acknowledged_after_min: float | None
    resolved_after_min: float | None


@dataclass(frozen=True)
class ClinicalReport:
    patient_name: str
    room: str
    timezone: str
    first_day: date
    last_day: date
    generated_at: str
    days: list[ReportDay]
    pattern_min: dict[str, float]
    alerts: list[ReportAlert]
    falls: int
    observed_h: float
    offline_h: float

    @property
    def period_gait(self) -> GaitSpeed | None:
        """The period's gait speed: the days' medians summarised the same way."""
        medians = [d.gait.median_mps for d in self.days if d.gait is not None]
        if not medians:
            return None
        p25, p50, p75 = np.percentile(medians, [25, 50, 75])
        return GaitSpeed(float(p50), float(p25), float(p75), sum(d.gait.bouts for d in self.days if d.gait))


def _gait(speeds: list[float]) -> GaitSpeed | None:
    if not speeds:
        return None
    p25, p50, p75 = np.percentile(speeds, [25, 50, 75])
    return GaitSpeed(float(p50), float(p25), float(p75), len(speeds))


def _minutes(start: datetime, end: datetime | None) -> float | None:
    return None if end is None else round((end - start).total_seconds() / 60.0, 1)


def clinical_report(
    session: Session, *, patient: Patient, first_day: date, last_day: date, staff: bool, now: datetime
) -> ClinicalReport:
    """The report of ``patient`` from ``first_day`` to ``last_day`` (the patient's calendar days, inclusive).
    A relative's (``staff`` false) leaves out the alerts meant for the operators."""
    if first_day > last_day or (last_day - first_day).days >= MAX_DAYS:
        raise InputError(f"from must be on or before to, at most {MAX_DAYS} days", field="from")
    zone = ZoneInfo(patient.timezone)
    start = datetime.combine(first_day, time(), zone)
    end = datetime.combine(last_day + timedelta(days=1), time(), zone)
    summaries = {s.day: s for s in results_repo.daily(session, patient.id, first_day.isoformat(), last_day.isoformat())}
    speeds: dict[date, list[float]] = {}
    for bout in results_repo.bouts(session, patient.id, start, end, limit=200_000):
        speeds.setdefault(bout.start_at.astimezone(zone).date(), []).append(bout.mean_speed_mps)
    days, patterns = [], Counter[str]()
    day = first_day
    while day <= last_day:
        s = summaries.get(day.isoformat())
        if s is not None:
            patterns.update({p: s.pattern_min.get(p, 0.0) for p in PATTERNS})
        days.append(
            ReportDay(
                day=day,
                observed_h=round(s.covered_min / 60.0, 1) if s else 0.0,
                active_min=round(s.active_min, 1) if s else 0.0,
                night_active_min=round(s.night_active_min, 1) if s else 0.0,
                distance_m=round(s.distance_m) if s else 0.0,
                gait=_gait(speeds.get(day, [])),
            )
        )
        day += timedelta(days=1)
    rows = alerts_repo.alerts_page(
        session,
        [patient.id],
        status=None,
        kind=None,
        severity=None,
        audience=None if staff else Audience.RELATIVES,
        since=start,
        until=end,
        limit=1000,
        before_id=None,
    )
    alerts = [
        ReportAlert(
            at=f"{a.start_at.astimezone(zone):%a %d %b} {wording.local_time(a.start_at, patient.timezone)}",
            event=wording.event_words(a.kind),
            severity=a.severity,
            status=a.status,
            acknowledged_after_min=_minutes(a.created_at, a.acknowledged_at),
            resolved_after_min=_minutes(a.created_at, a.resolved_at),
        )
        for a in sorted(rows, key=lambda a: a.start_at)
    ]
    observed_h = sum(d.observed_h for d in days)
    elapsed_h = max(0.0, (min(end, now) - start).total_seconds() / 3600.0)
    profile = patients_repo.profiles(session, [patient.id]).get(patient.id)
    return ClinicalReport(
        patient_name=patient.display_name,
        room=profile.room if profile else "",
        timezone=patient.timezone,
        first_day=first_day,
        last_day=last_day,
        generated_at=f"{now.astimezone(zone):%d %b %Y} {wording.local_time(now, patient.timezone)}",
        days=days,
        pattern_min={p: round(patterns[p], 1) for p in PATTERNS},
        alerts=alerts,
        falls=sum(1 for a in rows if a.kind == AlertKind.FALL),
        observed_h=round(observed_h, 1),
        offline_h=round(max(0.0, elapsed_h - observed_h), 1),
    )
