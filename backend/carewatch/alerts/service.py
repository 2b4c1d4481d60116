"""Alerts and subscriptions as the worker and the API use them: raise and notify,
subscribe (secret shown once), test-send."""

from __future__ import annotations

from datetime import datetime, timedelta

from sqlalchemy.orm import Session

from carewatch.alerts import payload, secrets
from carewatch.alerts.settings import WebhookSettings
from carewatch.alerts.targets import check_target
from carewatch.behaviour.rules import KINDS, Candidate
from carewatch.errors import InputError
from carewatch.store import alerts as store
from carewatch.store.alert_models import Alert, WebhookSubscription
from carewatch.store.models import utcnow

ALERT_CREATED = "alert.created"
ALERT_WITHDRAWN = "alert.withdrawn"
TEST_EVENT = "webhook.test"


def notify(session: Session, alert: Alert, settings: WebhookSettings, now: datetime) -> int:
    """Queue one delivery per matching subscription; returns how many."""
    if not alert.notify or alert.audience != "relatives":
        return 0
    data = payload.alert_data(alert, settings.dashboard_url)
    n = 0
    for sub in store.matching_subscriptions(session, alert):
        store.add_delivery(session, sub.id, alert.id, ALERT_CREATED, payload.body(ALERT_CREATED, data, now), now)
        n += 1
    return n


def raise_and_notify(session: Session, patient_id: int, candidate: Candidate, settings: WebhookSettings, *,
                     window_id: int | None = None, actor: str = store.SYSTEM) -> tuple[Alert, bool]:
    """:func:`carewatch.store.alerts.raise_alert`, then deliveries for a new alert."""
    now = utcnow()
    alert, created = store.raise_alert(session, patient_id, candidate, window_id=window_id, actor=actor, now=now)
    if created:
        notify(session, alert, settings, now)
    return alert, created


def withdraw_misattributed(session: Session, device_id: int, since: datetime, settings: WebhookSettings) -> int:
    """After a correction of the board's assignments from ``since`` on: withdraw the alerts raised for a
    patient who did not wear it (:func:`carewatch.store.alerts.withdraw_misattributed`) and send
    ``alert.withdrawn`` to the subscriptions that were sent them; returns how many were withdrawn."""
    now = utcnow()
    withdrawn = store.withdraw_misattributed(session, device_id, since, now)
    for alert in withdrawn:
        body = payload.body(ALERT_WITHDRAWN, payload.alert_data(alert, settings.dashboard_url), now)
        for sub in store.notified_subscriptions(session, alert.id, ALERT_CREATED):
            store.add_delivery(session, sub.id, alert.id, ALERT_WITHDRAWN, body, now)
    return len(withdrawn)


def subscribe(session: Session, pepper: bytes, settings: WebhookSettings, patient_id: int, url: str, *,
              kinds: list[str] | None = None, min_severity: str = "info", description: str = "",
              created_by: str = "") -> tuple[WebhookSubscription, str]:
    """A new subscription and its ``whsec_…`` secret (returned here only); the URL is stored normalised."""
    url = check_target(url, allow_private=settings.allow_private_targets)
    unknown = [k for k in kinds or [] if k not in KINDS]
    if unknown:
        raise InputError(f"unknown alert kinds {unknown}; choose from {', '.join(KINDS)}", field="kinds")
    secret = secrets.new_secret()
    nonce, ciphertext = secrets.encrypt(pepper, secret)
    sub = store.add_subscription(session, patient_id, url, kinds=list(kinds or []), min_severity=min_severity,
                                 secret_nonce=nonce, secret_ciphertext=ciphertext, description=description,
                                 created_by=created_by)
    return sub, secret


def rotate_secret(session: Session, pepper: bytes, sub: WebhookSubscription, *, overlap_s: float,
                  now: datetime | None = None) -> str:
    """A new ``whsec_…`` secret for ``sub`` (returned here only); the current one keeps signing beside it
    for ``overlap_s`` (0: at once replaced).  A rotation during an overlap ends the older overlap."""
    now = now or utcnow()
    secret = secrets.new_secret()
    sub.previous_secret_nonce, sub.previous_secret_ciphertext = sub.secret_nonce, sub.secret_ciphertext
    sub.previous_secret_expires_at = now + timedelta(seconds=overlap_s)
    sub.secret_nonce, sub.secret_ciphertext = secrets.encrypt(pepper, secret)
    sub.secret_rotated_at = now
    if overlap_s <= 0:
        sub.previous_secret_nonce = sub.previous_secret_ciphertext = sub.previous_secret_expires_at = None
    return secret


def send_test(session: Session, subscription_id: int) -> int:
    """Queue a ``webhook.test`` message to the endpoint now; returns the delivery id."""
    sub = session.get(WebhookSubscription, subscription_id)
    if sub is None:
        raise InputError("no such subscription", field="subscription_id")
    now = utcnow()
    data = {"subscription_id": sub.id, "patient_id": sub.patient_id, "message": "CareWatch test delivery"}
    return store.add_delivery(session, sub.id, None, TEST_EVENT, payload.body(TEST_EVENT, data, now), now).id
