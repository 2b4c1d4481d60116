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
    EMAIL = "email"
    """An e-mail to a confirmed address through the site's mail relay (``CAREWATCH_MAIL_*``)."""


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
    INCIDENT_UPDATED = "incident.updated"
    """Another alert of an incident the subscription was told of (no signal after the fall): what changed."""
    TEST = "webhook.test"
    EMAIL_CONFIRMATION = "email.confirmation"
    """The e-mail asking the owner of an address to confirm it (no alert goes to it before)."""


class FollowUp(StrEnum):
    """What a subscription may hear about an incident after its first message (``follow_ups``)."""

    UPDATED = "updated"
    """``incident.updated``: another alert of the incident (the board silent after the fall)."""
    ACKNOWLEDGED = "acknowledged"
    RESOLVED = "resolved"
    WITHDRAWN = "withdrawn"
    ESCALATED = "escalated"
    """``alert.renotified`` and ``alert.escalated``: staff's reminders while nobody has acknowledged."""

    @classmethod
    def of(cls, event: EventType) -> FollowUp:
        return {
            EventType.INCIDENT_UPDATED: cls.UPDATED,
            EventType.ALERT_ACKNOWLEDGED: cls.ACKNOWLEDGED,
            EventType.ALERT_RESOLVED: cls.RESOLVED,
            EventType.ALERT_WITHDRAWN: cls.WITHDRAWN,
            EventType.ALERT_RENOTIFIED: cls.ESCALATED,
            EventType.ALERT_ESCALATED: cls.ESCALATED,
        }[event]


STAFF_ONLY = (FollowUp.ESCALATED,)
"""Follow-ups a relative's subscription leaves out unless chosen: the staff's escalation steps."""


class Urgency(StrEnum):
    """How loudly a message asks for attention (ntfy priority 5 / 4 / 3, Apprise failure / warning / info)."""

    URGENT = "urgent"
    HIGH = "high"
    NORMAL = "normal"


class MailSecurity(StrEnum):
    """How the connection to the mail relay is protected."""

    STARTTLS = "starttls"
    """Plain SMTP upgraded with STARTTLS before the login (port 587, the usual submission port)."""
    TLS = "tls"
    """TLS from the first byte (SMTPS, port 465)."""
    NONE = "none"
    """No encryption: a relay on this machine or a local test sink only."""


class TokenPurpose(StrEnum):
    """What the signed token of a link in an e-mail may do (:mod:`carewatch.webhooks.tokens`)."""

    CONFIRM = "confirm"
    UNSUBSCRIBE = "unsubscribe"


class LinkOutcome(StrEnum):
    """What following the link of an e-mail did."""

    DONE = "done"
    ALREADY = "already"
    """Confirmed, or unsubscribed, before."""
    EXPIRED = "expired"
    INVALID = "invalid"
    """Altered, of a subscription deleted since, or superseded by a newer confirmation e-mail."""
