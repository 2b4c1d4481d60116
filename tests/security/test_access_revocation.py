"""Probe finding 1 against a real uvicorn and a real receiver: revoked access stops notifying at once.

A relative subscribes to their patient's alerts; then they are unlinked, disabled, or given another
role (one case each), or their link disappears behind the API's back.  No alert raised afterwards
reaches their endpoint, deliveries already queued are cancelled, and the subscription says why.
"""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import delete

from carewatch.alerts.delivery import Dispatcher
from carewatch.alerts.listen import Receiver
from carewatch.alerts.service import raise_and_notify
from carewatch.alerts.settings import WebhookSettings
from carewatch.behaviour.rules import Candidate
from carewatch.store import alerts as alert_store
from carewatch.store.account_models import PatientRelative
from carewatch.store.models import utcnow

PEPPER = b"test-pepper"
HOOKS = WebhookSettings(allow_private_targets=True, poll_s=0.05)


@pytest.fixture
def loopback_targets(monkeypatch):
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")  # the receiver is on 127.0.0.1


@pytest.fixture
def subscribed(loopback_targets, site):
    """rel1's own subscription to p1's alerts, made through the API, with a receiver behind it."""
    receiver = Receiver(None).start()
    r = site.http.post(f"/api/v1/patients/{site.p1}/webhooks", headers=site.h["rel1"],
                       json={"url": receiver.url, "description": "my phone bridge"})
    assert r.status_code == 201, r.text
    yield site, receiver, r.json()["id"]
    receiver.stop()


def _fall(site, minutes_ago: float = 0.0):
    at = utcnow() - timedelta(minutes=minutes_ago)
    with site.db.write() as s:
        alert, created = raise_and_notify(s, site.p1, Candidate("fall", "critical", at, at, "fall in the hall",
                                                                {"path": "test"}), HOOKS)
        assert created
        return alert.id


def _send_all(site) -> int:
    dispatcher = Dispatcher(site.db, PEPPER, HOOKS, "test")
    try:
        return dispatcher.run_once()
    finally:
        dispatcher.close()


def test_the_subscription_works_while_access_lasts(subscribed):
    site, receiver, _ = subscribed
    _fall(site)
    assert _send_all(site) == 1 and len(receiver.received) == 1


@pytest.mark.parametrize("revoke", ["unlink", "disable", "role"])
def test_revoked_access_stops_delivery_at_once(subscribed, revoke):
    site, receiver, sub_id = subscribed
    _fall(site, minutes_ago=180)  # queued before the revocation, not sent yet
    admin = site.h["admin"]
    rel = site.users["rel1"]
    if revoke == "unlink":
        r = site.http.delete(f"/api/v1/patients/{site.p1}/relatives/{rel}", headers=admin)
    elif revoke == "disable":
        r = site.http.patch(f"/api/v1/users/{rel}", headers=admin, json={"disabled": True})
    else:
        r = site.http.patch(f"/api/v1/users/{rel}", headers=admin, json={"role": "nurse"})
    assert r.status_code in (200, 204), r.text
    sub = site.http.get(f"/api/v1/webhooks/{sub_id}", headers=admin).json()
    assert sub["disabled_at"] is not None and sub["disabled_reason"].startswith("access revoked")
    _fall(site)
    assert _send_all(site) == 0 and receiver.received == []
    with site.db.session() as s:
        assert {d.status for d in alert_store.deliveries_of(s, sub_id)} == {"cancelled"}


def test_access_lost_behind_the_apis_back_is_caught_before_sending(subscribed):
    site, receiver, sub_id = subscribed
    _fall(site)  # queued while the link exists
    with site.db.write() as s:  # e.g. an operator's SQL, a restore: no API call revoked anything
        s.execute(delete(PatientRelative).where(PatientRelative.user_id == site.users["rel1"]))
    assert _send_all(site) == 0 and receiver.received == []
    sub = site.http.get(f"/api/v1/webhooks/{sub_id}", headers=site.h["admin"]).json()
    assert sub["disabled_reason"].startswith("access revoked")
    _fall(site, minutes_ago=360)
    with site.db.session() as s:
        assert {d.status for d in alert_store.deliveries_of(s, sub_id)} == {"cancelled"}


def test_other_relatives_and_the_operators_subscriptions_keep_working(subscribed):
    site, receiver, _ = subscribed
    other = Receiver(None).start()
    try:
        with site.db.write() as s:
            from carewatch.alerts.service import subscribe
            subscribe(s, PEPPER, HOOKS, site.p1, other.url, created_by="cli")
        site.http.delete(f"/api/v1/patients/{site.p1}/relatives/{site.users['rel1']}", headers=site.h["admin"])
        _fall(site)
        assert _send_all(site) == 1 and len(other.received) == 1 and receiver.received == []
    finally:
        other.stop()
