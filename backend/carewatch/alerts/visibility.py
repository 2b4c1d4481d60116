"""What a relative sees of an alert and of its trail.

Staff see everything.  A relative (who only ever sees alerts of the
``relatives`` audience of their own patients) sees what happened and when,
not who on the staff did it nor what the staff wrote:

* the alert: ``acknowledged_by`` / ``resolved_by`` (and the acknowledger's
  name) read ``care staff`` (or ``system``), the acknowledge and resolve notes
  and the staff's snoozes are left out;
* the trail: the entries of what happened (created, updated, acknowledged,
  resolved, escalated, withdrawn) without notes, with the same actor names; a
  note is staff-only unless it was added with ``visibility: relatives``.
  Snoozes are the staff's, as on the alert: their entries are left out, and
  so is the snooze a new alert was raised under (``snoozed_until``), which
  would tell when the staff silenced whom.
"""

from __future__ import annotations

from carewatch.alerts.enums import AuditAction, NoteVisibility
from carewatch.alerts.repository import SYSTEM
from carewatch.alerts.schemas import AlertOut, AuditOut

STAFF = "care staff"
PRIVATE_DETAILS = ("note", "text", "snoozed_until")


def _actor(name: str | None) -> str | None:
    if name is None:
        return None
    return name if name == SYSTEM else STAFF


def alert_for_relative(alert: AlertOut) -> AlertOut:
    return alert.model_copy(
        update={
            "acknowledged_by": _actor(alert.acknowledged_by),
            "acknowledged_by_name": _actor(alert.acknowledged_by),
            "acknowledge_note": None,
            "snoozed_until": None,
            "snoozed_by_name": None,
            "snooze_scope": None,
            "resolved_by": _actor(alert.resolved_by),
            "resolved_by_name": _actor(alert.resolved_by),
            "resolve_note": None,
        }
    )


def trail_for_relative(entries: list[AuditOut]) -> list[AuditOut]:
    shown = []
    for entry in entries:
        shared = entry.action == AuditAction.NOTE and entry.details.get("visibility") == NoteVisibility.RELATIVES
        if (entry.action == AuditAction.NOTE and not shared) or entry.action == AuditAction.SNOOZED:
            continue
        details = entry.details if shared else {k: v for k, v in entry.details.items() if k not in PRIVATE_DETAILS}
        actor = _actor(entry.actor)
        shown.append(entry.model_copy(update={"actor": actor, "actor_name": actor, "details": details}))
    return shown
