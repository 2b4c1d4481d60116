"""The JSON body of every message (Standard Webhooks: ``type``, ``timestamp``, ``data``) and the notice
a channel sends from it.

A delivery's body is fixed when it is queued: a webhook receives it byte for byte, a channel reads its
title, text, severity, kind and link (:func:`notice`), so both tell the same.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from carewatch.alerts.models import Alert
from carewatch.webhooks.enums import EventType, Urgency
from carewatch.webhooks.message import Message, PatientFacts, urgency


def dashboard_link(dashboard_url: str, alert: Alert) -> str:
    """The patient's screen of the dashboard (a hash route: the app keeps it through the login), naming the alert."""
    return f"{dashboard_url.rstrip('/')}/#/patients/{alert.patient_id}?alert={alert.id}"


def alert_data(
    alert: Alert,
    patient: PatientFacts,
    message: Message,
    *,
    link: str,
    by: str | None = None,
    incident_title: str | None = None,
) -> dict[str, Any]:
    """``incident_id``: the first alert of the incident (the thread); ``incident_title``: its first message's
    title (the subject an e-mail thread keeps)."""
    incident_id = alert.incident_id or alert.id
    return {
        "id": f"alert_{alert.id}",
        "alert_id": alert.id,
        "incident_id": incident_id,
        "incident_title": incident_title or message.title,
        "patient_id": alert.patient_id,
        "patient_name": patient.name,
        "patient_room": patient.room,
        "patient_timezone": patient.timezone,
        "kind": alert.kind,
        "severity": alert.severity,
        "status": alert.status,
        "escalation_level": alert.escalation_level,
        "summary": alert.summary,
        "start_at": alert.start_at.isoformat(),
        "end_at": alert.end_at.isoformat(),
        "evidence": alert.evidence,
        "window_id": alert.window_id,
        "by": by,
        "title": message.title,
        "text": message.text,
        "dashboard_url": link,
    }


def test_data(subscription_id: int, patient_id: int, message: Message) -> dict[str, Any]:
    return {
        "subscription_id": subscription_id,
        "patient_id": patient_id,
        "message": "CareWatch test delivery",
        "title": message.title,
        "text": message.text,
    }


def confirmation_data(
    subscription_id: int, patient_id: int, message: Message, *, link: str, expires_at: datetime
) -> dict[str, Any]:
    return {
        "subscription_id": subscription_id,
        "patient_id": patient_id,
        "title": message.title,
        "text": message.text,
        "confirm_url": link,
        "expires_at": expires_at.isoformat(),
    }


def body(event_type: str, data: dict[str, Any], at: datetime) -> str:
    """Compact JSON, signed and sent byte for byte on every attempt."""
    return json.dumps(
        {"type": event_type, "timestamp": at.isoformat(), "data": data},
        separators=(",", ":"),
        sort_keys=True,
        default=str,
    )


def data_of(body_: str) -> dict[str, Any]:
    """The ``data`` of a queued body."""
    data: dict[str, Any] = json.loads(body_)["data"]
    return data


def link_of(body_: str) -> str:
    """The dashboard link a queued body carries."""
    return str(json.loads(body_)["data"]["dashboard_url"])


@dataclass(frozen=True)
class Notice:
    """What a channel sends: a title and a text, how urgent, what about, and where to look."""

    event: EventType
    title: str
    text: str
    kind: str | None
    severity: str | None
    link: str | None

    @property
    def urgency(self) -> Urgency:
        return urgency(self.event, self.severity)


def notice(body_: str) -> Notice:
    message = json.loads(body_)
    data = message["data"]
    return Notice(
        event=EventType(message["type"]),
        title=data["title"],
        text=data["text"],
        kind=data.get("kind"),
        severity=data.get("severity"),
        link=data.get("dashboard_url"),
    )
