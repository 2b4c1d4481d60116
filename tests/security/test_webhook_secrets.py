"""Probe finding 11 (the rest) against a real uvicorn and a real receiver: signing secrets rotate with an
overlap (Standard Webhooks: several signatures), and only admins read what an endpoint answered."""

from __future__ import annotations

import pytest
from standardwebhooks.webhooks import Webhook, WebhookVerificationError

from carewatch.webhooks.delivery import Dispatcher
from carewatch.webhooks.listen import Receiver
from carewatch.webhooks.settings import WebhookSettings

PEPPER = b"test-pepper"
HOOKS = WebhookSettings(allow_private_targets=True)


@pytest.fixture
def loopback_targets(monkeypatch):
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")


@pytest.fixture
def receiver():
    r = Receiver(None).start()
    yield r
    r.stop()


def _subscribe(site, receiver, who: str = "rel1") -> tuple[int, str]:
    r = site.http.post(f"/api/v1/patients/{site.p1}/webhooks", headers=site.h[who], json={"url": receiver.url})
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["secret"]


def _deliver_test(site, sub_id: int, who: str = "rel1") -> None:
    assert site.http.post(f"/api/v1/webhooks/{sub_id}/test", headers=site.h[who]).status_code == 202
    dispatcher = Dispatcher(site.db, PEPPER, HOOKS, "test")
    try:
        assert dispatcher.run_once() == 1
    finally:
        dispatcher.close()


def _verifies(secret: str, record: dict) -> bool:
    try:
        Webhook(secret).verify(record["body"], record["headers"])
        return True
    except WebhookVerificationError:
        return False


def test_rotation_signs_with_both_secrets_during_the_overlap(loopback_targets, site, receiver):
    sub_id, old = _subscribe(site, receiver)
    r = site.http.post(f"/api/v1/webhooks/{sub_id}/secret", headers=site.h["rel1"], json={"overlap_hours": 24})
    assert r.status_code == 200, r.text
    new = r.json()["secret"]
    assert new != old and new.startswith("whsec_") and r.json()["previous_secret_expires_at"]
    assert "secret" not in site.http.get(f"/api/v1/webhooks/{sub_id}", headers=site.h["rel1"]).json()
    _deliver_test(site, sub_id)
    (record,) = receiver.received
    assert len(record["signature"].split(" ")) == 2
    assert _verifies(old, record) and _verifies(new, record)  # receivers switch at their own pace


def test_rotation_without_overlap_retires_the_old_secret_at_once(loopback_targets, site, receiver):
    sub_id, old = _subscribe(site, receiver, who="admin")
    new = site.http.post(
        f"/api/v1/webhooks/{sub_id}/secret", headers=site.h["admin"], json={"overlap_hours": 0}
    ).json()["secret"]
    _deliver_test(site, sub_id, who="admin")
    (record,) = receiver.received
    assert _verifies(new, record) and not _verifies(old, record)


@pytest.mark.parametrize(
    ("who", "body", "status"),
    [
        ("nurse", {}, 403),
        ("rel2", {}, 404),
        ("rel1", {"overlap_hours": 1e9}, 422),
        ("rel1", {"overlap_hours": "NaN"}, 422),
        ("rel1", {"overlap_hours": -1}, 422),
    ],
)
def test_who_may_rotate_and_bad_overlaps(loopback_targets, site, receiver, who, body, status):
    sub_id, _ = _subscribe(site, receiver)
    r = site.http.post(f"/api/v1/webhooks/{sub_id}/secret", headers=site.h[who], json=body)
    assert r.status_code == status and r.headers["content-type"].startswith("application/problem+json")


def test_only_admins_read_what_an_endpoint_answered(loopback_targets, site):
    """A relative's webhook must not be a way to read what some server says (SSRF read)."""
    talkative = Receiver("whsec_" + "A" * 32).start()  # not the subscription's secret: answers 400 with text
    try:
        sub_id, _ = _subscribe(site, talkative)
        _deliver_test(site, sub_id)
        url = f"/api/v1/webhooks/{sub_id}/deliveries"
        (seen,) = site.http.get(url, headers=site.h["rel1"]).json()
        assert seen["log"][0]["status_code"] == 400 and seen["log"][0]["response_head"] is None
        (admin_view,) = site.http.get(url, headers=site.h["admin"]).json()
        assert admin_view["log"][0]["response_head"].startswith("bad signature")
        (nurse_view,) = site.http.get(url, headers=site.h["nurse"]).json()
        assert nurse_view["log"][0]["response_head"] is None
    finally:
        talkative.stop()
