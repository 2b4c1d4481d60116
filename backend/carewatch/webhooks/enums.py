"""Statuses, channels, event types and follow-ups of the webhooks domain."""

from __future__ import annotations

from enum import StrEnum


class DeliveryStatus(StrEnum):
    """A delivery waits (``pending``), is leased by a dispatcher (``sending``), then ends."""

    PENDING = "pending"
    SENDING = "sending"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


IN_FLIGHT = (DeliveryStatus.PENDING, DeliveryStatus.SENDING)


class Channel(StrEnum):
    """How a subscription's messages travel."""

    WEBHOOK = "webhook"
    """A signed Standard Webhooks POST of the JSON body (integrators, care-home systems)."""
    APPRISE = "apprise"
    """A title and a text through an Apprise URL (e-mail, ntfy, Telegram, Pushover, …) for a person to read."""


class EventType(StrEnum):
    """The ``type`` of a Standard Webhooks message."""

    ALERT_CREATED = "alert.created"
    ALERT_ACKNOWLEDGED = "alert.acknowledged"
    """A member of staff has taken the alert on."""
    ALERT_RESOLVED = "alert.resolved"
    ALERT_WITHDRAWN = "alert.withdrawn"
    ALERT_RENOTIFIED = "alert.renotified"
    """Nobody acknowledged the alert in time: sent again as it reaches all staff on duty."""
    ALERT_ESCALATED = "alert.escalated"
    """Still unacknowledged: escalated to the admins (the last step)."""
    TEST = "webhook.test"


class FollowUp(StrEnum):
    """What a subscription may hear about an alert after its ``alert.created`` (``follow_ups``)."""

    ACKNOWLEDGED = "acknowledged"
    RESOLVED = "resolved"
    WITHDRAWN = "withdrawn"
    ESCALATED = "escalated"
    """``alert.renotified`` and ``alert.escalated``."""

    @classmethod
    def of(cls, event: EventType) -> FollowUp:
        return {
            EventType.ALERT_ACKNOWLEDGED: cls.ACKNOWLEDGED,
            EventType.ALERT_RESOLVED: cls.RESOLVED,
            EventType.ALERT_WITHDRAWN: cls.WITHDRAWN,
            EventType.ALERT_RENOTIFIED: cls.ESCALATED,
            EventType.ALERT_ESCALATED: cls.ESCALATED,
        }[event]


class Urgency(StrEnum):
    """How loudly a message asks for attention (ntfy priority 5 / 4 / 3, Apprise failure / warning / info)."""

    URGENT = "urgent"
    HIGH = "high"
    NORMAL = "normal"
