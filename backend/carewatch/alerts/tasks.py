"""What the worker runs for alarm management: a board that falls silent after a fall, and escalation of
alerts that nobody acknowledges.  Each function works in the caller's transaction."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime, timedelta

from sqlalchemy.orm import Session

from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import service
from carewatch.alerts.enums import EscalationTier, Severity, SnoozeScope
from carewatch.alerts.settings import AlertSettings
from carewatch.behaviour import rules
from carewatch.webhooks.settings import WebhookSettings
from carewatch.windows.repository import WornBoard


def silence_cause(
    session: Session,
    *,
    patient_id: int,
    silent_from: datetime,
    th: rules.Thresholds,
    impact_before: Callable[[], datetime | None],
) -> str | None:
    """Why the silence from ``silent_from`` on is an emergency, in words, or None when it is not.

    A fall that started at most ``no_signal_fall_window_s`` before it, a critical alert still open, or
    an impact in the board's last frames (``impact_before``: the fall detector on whatever evidence
    followed it; asked last, it reads frames).
    """
    fall = alerts_repo.fall_since(
        session, patient_id, silent_from - timedelta(seconds=th.no_signal_fall_window_s), silent_from
    )
    if fall is not None:
        return f"after a possible fall at {fall.start_at:%H:%M} UTC"
    critical = alerts_repo.unresolved_critical(session, patient_id)
    if critical is not None:
        return f"while a critical alert ({critical.kind.replace('_', ' ')}) is open"
    impact_at = impact_before()
    if impact_at is not None:
        return f"right after an impact at {impact_at:%H:%M:%S} UTC"
    return None


def watch_silence(
    session: Session,
    *,
    board: WornBoard,
    now: datetime,
    webhooks: WebhookSettings,
    impact_before: Callable[[], datetime | None],
) -> bool:
    """Raise ``no_signal_after_fall`` for ``board`` when its silence has a cause (:func:`silence_cause`);
    once per silence.  Returns whether an alert was raised."""
    if board.last_frame_at is None:
        return False
    th = rules.Thresholds.effective(alerts_repo.thresholds_of(session, board.patient_id))
    if (now - board.last_frame_at).total_seconds() < th.no_signal_after_s:
        return False
    if alerts_repo.silence_alert(session, board.patient_id, board.last_frame_at) is not None:
        return False
    cause = silence_cause(
        session, patient_id=board.patient_id, silent_from=board.last_frame_at, th=th, impact_before=impact_before
    )
    if cause is None:
        return False
    candidate = rules.no_signal_after_fall(board.device_id, board.serial_number, board.last_frame_at, now, cause, th)
    return candidate is not None and service.raise_and_notify(session, board.patient_id, candidate, webhooks)[1]


def escalate_due(session: Session, *, now: datetime, settings: AlertSettings, webhooks: WebhookSettings) -> int:
    """Take the next escalation step of every open alert whose delay has passed since its last step
    (critical: ``escalate_critical_after_s``, warning: ``escalate_warning_after_s``), unless a snooze of
    its kind silences the staff; returns the steps taken."""
    after_s: dict[str, float] = {
        Severity.CRITICAL: settings.escalate_critical_after_s,
        Severity.WARNING: settings.escalate_warning_after_s,
    }
    steps = 0
    for alert in alerts_repo.escalation_due(session, now=now, after_s=after_s, last_level=EscalationTier.ADMINS):
        if alerts_repo.active_snooze(session, alert.patient_id, alert.kind, now, silencing=SnoozeScope.STAFF):
            continue
        service.escalate(session, alert=alert, now=now, settings=webhooks)
        steps += 1
    return steps
