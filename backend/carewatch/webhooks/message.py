"""What a relative reads: the title and text of every message, in plain words.

Who (the patient's name and room), what (the event in words), when (local time in the patient's zone,
the zone named), what happens next, and where to look (a dashboard link that survives the login).
The same words go into an Apprise notification (title and body) and into the webhook's JSON
(``data.title``, ``data.text``) beside the machine-readable fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from zoneinfo import ZoneInfo

from sqlalchemy.orm import Session

from carewatch.accounts import repository as accounts_repo
from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import wording
from carewatch.alerts.enums import Severity
from carewatch.alerts.models import Alert
from carewatch.patients import repository as patients_repo
from carewatch.webhooks.enums import EventType, Urgency


@dataclass(frozen=True)
class PatientFacts:
    name: str
    room: str
    timezone: str

    @property
    def who(self) -> str:
        return wording.who(self.name, self.room)


@dataclass(frozen=True)
class Message:
    title: str
    text: str


def patient_facts(session: Session, patient_id: int) -> PatientFacts:
    patient = patients_repo.get_patient(session, patient_id)
    profile = patients_repo.profiles(session, [patient_id]).get(patient_id)
    room = profile.room if profile else ""
    if patient is None:  # deleted since: the message still says whose it was
        return PatientFacts(f"Patient {patient_id}", room, "UTC")
    return PatientFacts(patient.display_name, room, patient.timezone)


def actor_words(session: Session, actor: str) -> str | None:
    """The person behind ``actor`` (a username) as a relative may read it; None for the system."""
    if actor == alerts_repo.SYSTEM:
        return None
    user = accounts_repo.user_by_username(session, actor)
    return "a member of staff" if user is None else wording.person(user.display_name, user.role)


TITLE_PREFIX: dict[EventType, str] = {
    EventType.ALERT_CREATED: "",
    EventType.INCIDENT_UPDATED: "Update: ",
    EventType.ALERT_RENOTIFIED: "Still not acknowledged: ",
    EventType.ALERT_ESCALATED: "Escalated: ",
    EventType.ALERT_ACKNOWLEDGED: "Acknowledged: ",
    EventType.ALERT_RESOLVED: "Resolved: ",
    EventType.ALERT_WITHDRAWN: "Withdrawn: ",
}


def urgency(event: EventType, severity: str | None) -> Urgency:
    """How loudly a message asks for attention: news of an alert (raised, still unanswered, escalated)
    as loud as its severity; follow-ups that say it is in hand, and tests, at normal priority."""
    if severity is None or event not in (
        EventType.ALERT_CREATED,
        EventType.INCIDENT_UPDATED,
        EventType.ALERT_RENOTIFIED,
        EventType.ALERT_ESCALATED,
    ):
        return Urgency.NORMAL
    return {Severity.CRITICAL: Urgency.URGENT, Severity.WARNING: Urgency.HIGH}.get(Severity(severity), Urgency.NORMAL)


def _next_step(alert: Alert, patient: PatientFacts, event: EventType, at: datetime, by: str | None, root: Alert) -> str:
    when = wording.local_time(at, patient.timezone)
    waited = wording.minutes((at - alert.created_at).total_seconds())
    match event:
        case EventType.ALERT_CREATED:
            return "The nurse on duty has been alerted."
        case EventType.INCIDENT_UPDATED:
            return (
                f"This follows the {wording.event_words(root.kind)} at {wording.local_time(root.start_at, patient.timezone)}."
                " The nurse on duty has been alerted."
            )
        case EventType.ALERT_RENOTIFIED:
            return f"Nobody has acknowledged it after {waited}, so all staff on duty have now been alerted."
        case EventType.ALERT_ESCALATED:
            return f"It is still not acknowledged after {waited}; the care home's managers have now been alerted."
        case EventType.ALERT_ACKNOWLEDGED:
            return f"{wording.capitalised(by or 'a member of staff')} acknowledged it at {when} and is looking after {patient.name}."
        case EventType.ALERT_RESOLVED:
            if by is None:
                return f"CareWatch closed it automatically at {when}: the cause is over."
            return f"{wording.capitalised(by)} marked it resolved at {when}."
        case EventType.ALERT_WITHDRAWN:
            return f"Please disregard it: the board was not {patient.name}'s at that time (the record was corrected at {when})."
    raise ValueError(f"{event} is not an event of an alert")


def alert_message(
    alert: Alert,
    patient: PatientFacts,
    event: EventType,
    *,
    at: datetime,
    by: str | None,
    link: str,
    root: Alert | None = None,
) -> Message:
    """The message of ``event`` about ``alert`` at ``at``; ``by``: who acted, in :func:`actor_words`;
    ``root``: the first alert of its incident (an update says what it follows)."""
    prefix = TITLE_PREFIX[event]
    if urgency(event, alert.severity) == Urgency.URGENT:
        prefix = f"Urgent, {prefix[:1].lower()}{prefix[1:]}" if prefix else "Urgent: "
    title = f"{prefix}{wording.event_words(alert.kind)} – {patient.who}"
    headline = wording.headline(
        kind=alert.kind,
        start_at=alert.start_at,
        patient_name=patient.name,
        room=patient.room,
        timezone=patient.timezone,
    )
    text = f"{headline}.\n{_next_step(alert, patient, event, at, by, root or alert)}\nOpen CareWatch: {link}"
    return Message(wording.capitalised(title), text)


def message_of_test(patient: PatientFacts) -> Message:
    return Message(
        "CareWatch test message",
        f"This is a test from CareWatch. Alerts about {patient.who} will reach you like this.",
    )


def message_of_confirmation(patient: PatientFacts, *, address: str, link: str, expires_at: datetime) -> Message:
    """The e-mail asking the owner of ``address`` to confirm it before any alert goes to it."""
    day = expires_at.astimezone(ZoneInfo(patient.timezone))  # a patient's zone is checked when it is set
    until = f"{day:%d %B %Y}, {wording.local_time(expires_at, patient.timezone)}"
    return Message(
        f"Please confirm: CareWatch alerts about {patient.name}",
        f"CareWatch was asked to send the alerts about {patient.who} to {address}.\n"
        f"To start them, confirm that this is your address: {link}\n"
        f"The link works until {until}. If you did not ask for this, ignore this e-mail: nothing will be sent.",
    )
