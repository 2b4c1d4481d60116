"""The clinical report of a patient over a period: what a nurse hands to a doctor.

Gait speed (the "sixth vital sign") is the median and quartiles of the bout
speeds of a day or of the period, from bouts of at least ``MIN_BOUT_S``, and is
given only from ``MIN_BOUTS`` such bouts with ``MIN_WALKING_S`` of walking in
all: a figure always says how many bouts stand behind it.  Activity and
night-time minutes and the minutes of each walking pattern come from the daily
summaries; alerts come with how long they waited for a nurse; completeness is
the hours the boards were observed of the hours a board was worn (from its
assignment, and not before it was registered).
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
from carewatch.devices import repository as devices_repo
from carewatch.errors import InputError
from carewatch.limits import service as limits_service
from carewatch.limits.enums import LimitKind
from carewatch.limits.settings import LimitSettings
from carewatch.patients import repository as patients_repo
from carewatch.patients.models import Patient
from carewatch.results import repository as results_repo
from carewatch.windows.models import Bout

MAX_DAYS = 93
DEFAULT_DAYS = 7
PATTERNS = ("direct", "pacing", "lapping", "random", "unknown")
MIN_BOUT_S = 10.0
"""Shorter bouts are mostly starting and stopping (the first and last steps of a walk are slower than its
steady pace): they are left out of gait speed, as free-living gait studies leave out bouts under 10 s."""
MIN_BOUTS = 5
"""Fewer bouts give one walk's speed, not the patient's: their median and quartiles are not given."""
MIN_WALKING_S = 120.0
"""Nor is a figure given from under two minutes of walking in all (about a hundred strides)."""


@dataclass(frozen=True)
class Quartiles:
    median_mps: float
    p25_mps: float
    p75_mps: float


@dataclass(frozen=True)
class GaitSpeed:
    """Gait speed from ``bouts`` bouts of at least ``MIN_BOUT_S`` (``walking_s`` in all); ``shorter`` bouts
    were left out.  ``speed`` is None below ``MIN_BOUTS`` bouts or ``MIN_WALKING_S`` of walking."""

    bouts: int
    walking_s: float
    shorter: int
    speed: Quartiles | None


@dataclass(frozen=True)
class ReportDay:
    day: date
    observed_h: float
    active_min: float
    night_active_min: float
    distance_m: float
    gait: GaitSpeed


@dataclass(frozen=True)
class ReportAlert:
    at: str  # day and time in the patient's zone (the report names the zone once)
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
    period_gait: GaitSpeed
    observed_h: float
    worn_h: float
    """Hours of the period (up to now) a board was assigned to the patient, from its registration on."""
    offline_h: float


def _gait(bouts: list[Bout]) -> GaitSpeed:
    """The gait speed of ``bouts``: the median and quartiles of the speeds of those long enough, if enough."""
    kept = [b for b in bouts if (b.end_at - b.start_at).total_seconds() >= MIN_BOUT_S]
    walking_s = sum((b.end_at - b.start_at).total_seconds() for b in kept)
    speed = None
    if len(kept) >= MIN_BOUTS and walking_s >= MIN_WALKING_S:
        p25, p50, p75 = np.percentile([b.mean_speed_mps for b in kept], [25, 50, 75])
        speed = Quartiles(float(p50), float(p25), float(p75))
    return GaitSpeed(len(kept), walking_s, len(bouts) - len(kept), speed)


def _worn_s(session: Session, patient_id: int, start: datetime, end: datetime) -> float:
    """Seconds of ``[start, end)`` in which a board was assigned to the patient: each assignment from the later
    of its start and the board's registration (or the board's first window, for recordings imported or
    seeded from before it), overlapping assignments counted once."""
    assignments = devices_repo.assignments_of_patient(session, patient_id, start, end)
    devices = {a.device_id: devices_repo.get_device(session, a.device_id) for a in assignments}
    first_windows = results_repo.first_windows(session, list(devices))
    spans = []
    for a in assignments:
        device = devices[a.device_id]
        since = device.created_at if device is not None else a.start_at
        if a.device_id in first_windows:
            since = min(since, first_windows[a.device_id])
        lo, hi = max(start, a.start_at, since), min(end, a.end_at or end)
        if lo < hi:
            spans.append((lo, hi))
    total, reach = 0.0, start
    for lo, hi in sorted(spans):
        lo = max(lo, reach)
        if lo < hi:
            total += (hi - lo).total_seconds()
            reach = hi
    return total


def _period(first_day: date | None, last_day: date | None, today: date) -> tuple[date, date]:
    """The days asked for (default: the week up to the patient's today); :class:`InputError` for days that have
    not begun, a period ending before it starts or one longer than ``MAX_DAYS``."""
    for day, field in ((first_day, "from"), (last_day, "to")):
        if day is not None and day > today:
            raise InputError(
                f"{day} is after the patient's today ({today}): a report covers days that have begun", field=field
            )
    last = last_day or today
    first = first_day or last - timedelta(days=DEFAULT_DAYS - 1)
    if first > last or (last - first).days >= MAX_DAYS:
        raise InputError(f"from must be on or before to, at most {MAX_DAYS} days", field="from")
    return first, last


def _minutes(start: datetime, end: datetime | None) -> float | None:
    return None if end is None else round((end - start).total_seconds() / 60.0, 1)


def clinical_report(
    session: Session,
    *,
    patient: Patient,
    first_day: date | None,
    last_day: date | None,
    staff: bool,
    now: datetime,
) -> ClinicalReport:
    """The report of ``patient`` from ``first_day`` to ``last_day`` (the patient's calendar days, inclusive;
    default the week up to the patient's today, and none after it).  A relative's (``staff`` false) leaves
    out the alerts meant for the operators."""
    zone = ZoneInfo(patient.timezone)
    first_day, last_day = _period(first_day, last_day, now.astimezone(zone).date())
    start = datetime.combine(first_day, time(), zone)
    end = datetime.combine(last_day + timedelta(days=1), time(), zone)
    summaries = {s.day: s for s in results_repo.daily(session, patient.id, first_day.isoformat(), last_day.isoformat())}
    bouts = results_repo.bouts(session, patient.id, start, end, limit=200_000)
    by_day: dict[date, list[Bout]] = {}
    for bout in bouts:
        by_day.setdefault(bout.start_at.astimezone(zone).date(), []).append(bout)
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
                gait=_gait(by_day.get(day, [])),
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
            at=f"{a.start_at.astimezone(zone):%a %d %b %H:%M}",
            event=wording.event_words(a.kind),
            severity=a.severity,
            status=a.status,
            acknowledged_after_min=_minutes(a.created_at, a.acknowledged_at),
            resolved_after_min=_minutes(a.created_at, a.resolved_at),
        )
        for a in sorted(rows, key=lambda a: a.start_at)
    ]
    observed_h = sum(d.observed_h for d in days)
    worn_h = _worn_s(session, patient.id, start, min(end, now)) / 3600.0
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
        period_gait=_gait(bouts),
        observed_h=round(observed_h, 1),
        worn_h=round(worn_h, 1),
        offline_h=round(max(0.0, worn_h - observed_h), 1),
    )


def admit_pdf(session: Session, *, limits: LimitSettings, user_id: int, patient_id: int, now: datetime) -> None:
    """Count a PDF of ``patient_id``'s report for ``user_id`` against their limits and the patient's, or refuse
    it (:class:`carewatch.errors.ThrottledError`); commits.  An HTML report is not counted: it costs a query."""
    rules = limits_service.rules_for(limits, LimitKind.REPORT_PDF, user_id=user_id, patient_id=patient_id)
    limits_service.take(session, rules=rules, now=now)
    session.commit()
