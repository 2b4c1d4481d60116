"""Live status of patients: what the overview tiles show."""

from __future__ import annotations

from datetime import datetime, timedelta
from zoneinfo import ZoneInfo

from sqlalchemy.orm import Session

from carewatch.api.patients.schemas import LiveStatus, PatientOut, TodaySummary
from carewatch.behaviour.rules import Thresholds
from carewatch.store import accounts, results
from carewatch.store.models import Patient, utcnow

MOVING_MPS = 0.15
"""A latest speed above this counts as moving."""
RECENT_S = 60
"""The state is judged over the last seconds of the newest analysed window."""


def _state(speeds: list | None) -> str:
    if not speeds:
        return "unknown"
    recent = [s for s in speeds[-RECENT_S:] if s is not None]
    if not recent:
        return "unknown"
    return "moving" if recent[-1] > MOVING_MPS else "still"


def with_status(session: Session, patients: list[Patient], *, staff: bool, now: datetime | None = None
                ) -> list[PatientOut]:
    """The patients with their live status, as staff or as a relative sees them.

    A relative's view counts only the alerts relatives receive (not the
    admins' calibration drift or webhook failures) and leaves out the
    staff's notes on the patient.
    """
    now = now or utcnow()
    ids = [p.id for p in patients]
    profiles = accounts.profiles(session, ids)
    devices = results.current_devices(session, ids)
    alerts = results.open_alert_counts(session, ids, None if staff else "relatives")
    days = {p.id: now.astimezone(ZoneInfo(p.timezone)).date().isoformat() for p in patients}
    summaries = results.summaries_of_days(session, days)
    latest = results.latest_results(session, ids)
    offline = timedelta(seconds=Thresholds().offline_after_s)
    out = []
    for p in patients:
        boards = devices.get(p.id, [])
        last = max((b[2] for b in boards if b[2] is not None), default=None)
        start, speeds = latest.get(p.id, (None, None))
        if not boards:
            state = "no_device"
        elif last is None or now - last > offline:
            state = "no_data"
        else:
            state = _state(speeds)
        s = summaries.get(p.id)
        today = None if s is None else TodaySummary(
            day=s.day, active_min=s.active_min, still_min=s.still_min, covered_min=s.covered_min, n_bouts=s.n_bouts,
            distance_m=s.distance_m, night_active_min=s.night_active_min, pattern_min=s.pattern_min)
        prof = profiles.get(p.id)
        status = LiveStatus(
            state=state, state_at=None if start is None else start + timedelta(seconds=len(speeds or [])),
            last_frame_at=last, devices=[b[1] for b in boards], open_alerts=alerts.get(p.id, {}), today=today)
        out.append(PatientOut(id=p.id, display_name=p.display_name, timezone=p.timezone,
                              room=prof.room if prof else "", notes=prof.notes if prof and staff else "",
                              created_at=p.created_at, archived_at=p.archived_at, status=status))
    return out
