"""Notification channels through Apprise, end to end: an e-mail to a real SMTP server (aiosmtpd) and an
ntfy push to a real HTTP server, both on loopback, read as a relative reads them; the credential never in
an API answer; the private-target rule on a channel's server; quiet hours; follow-ups; the relative's own
list with an admin-made subscription; pause; Apprise's report in the attempt log."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
import sqlalchemy as sa
from sqlalchemy import select

from carewatch.accounts import repository as accounts_repo
from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import service as alerts_service
from carewatch.alerts.enums import AlertKind, Severity
from carewatch.alerts.service import raise_and_notify
from carewatch.errors import InputError
from carewatch.patients import repository as patients_repo
from carewatch.settings import get_settings
from carewatch.store import migrate
from carewatch.store.db import Database
from carewatch.store.models import utcnow
from carewatch.webhooks import channels, message, quiet, secrets
from carewatch.webhooks import repository as webhooks_repo
from carewatch.webhooks.delivery import Dispatcher
from carewatch.webhooks.enums import EventType
from carewatch.webhooks.listen import Receiver
from carewatch.webhooks.models import WebhookDelivery, WebhookSubscription
from carewatch.webhooks.service import Preferences, subscribe_channel
from tests.support import factories
from tests.support.api import assert_problem, make_user, session_for
from tests.support.worker import T0, hook_settings, wait_for
from tests.webhooks.conftest import SMTP_PASSWORD

V = "/api/v1"
NTFY_TOKEN = "tk_ntfysecret9d8c7b6a5"


@pytest.fixture
def home(client, db):
    """Bert Bloggs in room 2 (Europe/London); admin, nurse Nina Nurse (login ``nina.n``) and his daughter
    Dora (``dora.d``), linked; bearer headers by role."""
    patient = factories.patient(db, "Bert Bloggs", timezone="Europe/London", room="2")
    ids = {
        name: make_user(db, name, role)
        for name, role in (("admin", "admin"), ("nina.n", "nurse"), ("dora.d", "relative"))
    }
    with db.write() as s:
        accounts_repo.user_by_username(s, "nina.n").display_name = "Nina Nurse"
        patients_repo.link_relative(s, patient, ids["dora.d"], "daughter")
    headers = {
        role: session_for(db, ids[name])
        for role, name in (("admin", "admin"), ("nurse", "nina.n"), ("relative", "dora.d"))
    }
    return patient, ids, headers


@pytest.fixture
def ntfy():
    """An ntfy-style server: takes the JSON publish (``POST /``) and answers 200 as ntfy does."""
    server = Receiver(None, status=200).start()
    yield server
    server.stop()


def ntfy_url(server: Receiver, topic: str = "bert-bloggs") -> str:
    port = server.url.split(":")[2].split("/")[0]
    return f"ntfy://{NTFY_TOKEN}@127.0.0.1:{port}/{topic}"


def send_due(db, **settings) -> int:
    dispatcher = Dispatcher(db, get_settings().pepper, hook_settings(**settings))
    try:
        return dispatcher.run_once()
    finally:
        dispatcher.close()


def fall(db, patient, *, kind=AlertKind.FALL, severity=None) -> int:
    with db.write() as s:
        alert, created = raise_and_notify(s, patient, factories.candidate(kind, severity=severity), hook_settings())
        assert created
        return alert.id


def deliveries(db, sub_id=None):
    with db.session() as s:
        q = select(WebhookDelivery).order_by(WebhookDelivery.id)
        if sub_id is not None:
            q = q.where(WebhookDelivery.subscription_id == sub_id)
        return list(s.scalars(q))


def link(patient, alert_id) -> str:
    return f"{hook_settings().dashboard_url}/#/patients/{patient}?alert={alert_id}"


def test_email_reaches_a_real_smtp_server_in_words_a_relative_reads(client, db, home, smtp_sink):
    patient, ids, h = home
    r = client.post(
        f"{V}/patients/{patient}/webhooks",
        headers=h["admin"],
        json={"url": smtp_sink.url(), "for_user_id": ids["dora.d"], "description": "Dora's e-mail"},
    )
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["channel"] == "apprise" and created["secret"] is None and created["owner_id"] == ids["dora.d"]
    assert created["url"] == f"mailto://carewatch:****@127.0.0.1:{smtp_sink.port}/daughter%40example.org"
    alert_id = fall(db, patient)  # at T0: 10:00 UTC, 10:00 in London in December
    assert send_due(db) == 1
    (mail,) = smtp_sink.inbox
    assert mail["Subject"] == "Urgent: possible fall – Bert Bloggs, room 2"
    assert (mail["To"], mail["From"]) == ("daughter@example.org", "carewatch@example.org")
    text = mail.get_content()
    assert "Bert Bloggs, room 2: possible fall at 10:00 Europe/London." in text
    assert "The nurse on duty has been alerted." in text
    assert f"Open CareWatch: {link(patient, alert_id)}" in text
    log = client.get(f"{V}/webhooks/{created['id']}/deliveries", headers=h["admin"]).json()
    (attempt,) = log[0]["log"]
    assert (log[0]["status"], attempt["status_code"], attempt["error"]) == ("succeeded", None, None)
    assert attempt["response_head"] == "apprise success (E-Mail)"
    print(f"e-mail through Apprise to the local SMTP server: {attempt['latency_ms']:.0f} ms")
    # The credential is in no answer of the API, to the admin who typed it or to the relative who owns it.
    answers = [
        client.get(f"{V}/webhooks", headers=h["relative"]),
        client.get(f"{V}/webhooks/{created['id']}", headers=h["relative"]),
        client.get(f"{V}/patients/{patient}/webhooks", headers=h["admin"]),
        client.get(f"{V}/webhooks/{created['id']}/deliveries", headers=h["relative"]),
        client.get(f"{V}/alerts", headers=h["admin"]),
        client.patch(f"{V}/webhooks/{created['id']}", headers=h["relative"], json={"description": "mine"}),
    ]
    assert all(a.status_code == 200 for a in answers)
    assert not any(SMTP_PASSWORD in a.text for a in [r, *answers])
    with db.session() as s:  # at rest: encrypted
        row = s.get(WebhookSubscription, created["id"])
        assert SMTP_PASSWORD not in row.url and SMTP_PASSWORD.encode() not in row.secret_ciphertext
        assert secrets.decrypt(get_settings().pepper, row.secret_nonce, row.secret_ciphertext, secrets.CHANNEL_URL) == (
            smtp_sink.url()
        )


def test_ntfy_push_carries_title_priority_tags_and_the_click_link(db, ntfy):
    patient = factories.patient(db, "Bert Bloggs", timezone="Europe/London", room="2")
    with db.write() as s:
        sub = subscribe_channel(s, b"test-pepper", hook_settings(), patient, ntfy_url(ntfy), preferences=Preferences())
        assert NTFY_TOKEN not in sub.url
    critical = fall(db, patient)
    warning = fall(db, patient, kind=AlertKind.WANDERING)
    assert send_due(db) == 2
    pushes = {r["payload"]["title"]: r for r in ntfy.received}
    urgent = pushes["Urgent: possible fall – Bert Bloggs, room 2"]
    assert urgent["payload"]["topic"] == "bert-bloggs"
    assert urgent["payload"]["message"].startswith("Bert Bloggs, room 2: possible fall at 10:00 Europe/London.")
    headers = urgent["headers"]
    assert headers["x-priority"] == "max"  # Apprise's name of ntfy's priority 5, "urgent"
    assert set(headers["x-tags"].split(",")) == {"rotating_light", "fall", "critical"}
    assert headers["x-click"] == link(patient, critical)
    assert headers["authorization"] == f"Bearer {NTFY_TOKEN}"  # the credential reaches its server
    restless = pushes["Walking about restlessly – Bert Bloggs, room 2"]["headers"]
    assert (restless["x-priority"], restless["x-click"]) == ("high", link(patient, warning))
    with db.session() as s:
        latencies = [a.latency_ms for d in deliveries(db) for a in webhooks_repo.attempts_of(s, d.id)]
    print(f"ntfy push through Apprise to the local server: {', '.join(f'{ms:.0f} ms' for ms in latencies)}")


def test_apprise_failures_are_retried_and_logged_with_the_credential_masked(db):
    patient = factories.patient(db)
    flaky = Receiver(None, fail_first=1, status=200).start()
    try:
        with db.write() as s:
            sub = subscribe_channel(
                s, b"test-pepper", hook_settings(), patient, ntfy_url(flaky), preferences=Preferences()
            )
        fall(db, patient)
        dispatcher = Dispatcher(db, b"test-pepper", hook_settings(retry_schedule_s=(0, 0.2)))
        try:
            wait_for(lambda: dispatcher.run_once() >= 0 and deliveries(db)[0].status == "succeeded", 10)
        finally:
            dispatcher.close()
    finally:
        flaky.stop()
    with db.session() as s:
        first, second = webhooks_repo.attempts_of(s, deliveries(db, sub.id)[0].id)
    assert first.error.startswith("apprise failure (ntfy): warning: Failed to send ntfy notification")
    assert NTFY_TOKEN not in first.error and second.error is None
    assert len(flaky.received) == 2 and flaky.received[1]["payload"]["topic"] == "bert-bloggs"


def test_a_channel_to_a_private_host_is_refused_unless_allowed(db, smtp_sink):
    patient = factories.patient(db)
    strict = hook_settings(allow_private_targets=False)
    for url in (
        "ntfy://127.0.0.1:9/topic",
        smtp_sink.url(),
        "mailto://u:p@10.1.2.3?to=a@example.org&from=b@example.org",
    ):
        with db.write() as s, pytest.raises(InputError, match="not a public internet address"):
            subscribe_channel(s, b"test-pepper", strict, patient, url, preferences=Preferences())
    # a service whose server CareWatch cannot name: only with the admin's setting
    with db.write() as s, pytest.raises(InputError, match="ALLOW_UNCHECKED_CHANNELS"):
        subscribe_channel(s, b"test-pepper", strict, patient, "json://example.org/hook", preferences=Preferences())
    with db.write() as s:
        subscribe_channel(
            s,
            b"test-pepper",
            hook_settings(allow_unchecked_channels=True),
            patient,
            "json://example.org/hook",
            preferences=Preferences(),
        )
    # allowed when made (private targets allowed then), refused when sent (not any more): never reaches the server
    with db.write() as s:
        subscribe_channel(s, b"test-pepper", hook_settings(), patient, smtp_sink.url(), preferences=Preferences())
    fall(db, patient)
    assert send_due(db, allow_private_targets=False, retry_schedule_s=(0,)) == 2
    with db.session() as s:
        errors = {a.error for d in deliveries(db) for a in webhooks_repo.attempts_of(s, d.id)}
    assert smtp_sink.inbox == [] and all(e.startswith("refused target") for e in errors)


def test_the_api_refuses_a_private_channel_by_default(db, home, monkeypatch):
    from fastapi.testclient import TestClient

    from carewatch.api.app import create_app

    patient, _, h = home
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "false")
    with TestClient(create_app()) as c:
        r = c.post(f"{V}/patients/{patient}/webhooks", headers=h["relative"], json={"url": "ntfy://192.168.1.20/bert"})
        assert "not a public internet address" in assert_problem(r, 422)["detail"]
        r = c.post(f"{V}/patients/{patient}/webhooks", headers=h["relative"], json={"url": "nosuch://x/y"})
        assert "Apprise" in assert_problem(r, 422)["detail"]


def test_redaction_masks_every_credential_and_token():
    cases = {
        "mailtos://dora:pa55word@gmail.com": "pa55word",
        "ntfys://tk_abcdef123456@ntfy.example.org/bert": "tk_abcdef123456",
        "tgram://123456789:AAHk3bSecretToken/987654": "AAHk3bSecretToken",
        "pover://ukey1234567890123456789012345@atoken12345678901234567890123": "atoken12345678901234567890123",
    }
    for url, secret in cases.items():
        channel = channels.parse(url)
        assert secret not in channel.redacted and channel.redacted.split("://")[0] == url.split("://")[0]
    assert channels.parse("tgram://123456789:AAHk3bSecretToken/987654").server == channels.Server(
        "api.telegram.org", 443
    )
    assert channels.parse("ntfys://bert").server == channels.Server("ntfy.sh", 443)
    assert channels.parse("mailtos://dora:pw@gmail.com").server == channels.Server("smtp.gmail.com", 587)


def test_an_email_channel_always_shows_its_recipients():
    shown = {
        "mailtos://dora:pw@gmail.com": "mailtos://dora:****@gmail.com/dora%40gmail.com",  # to herself
        "mailto://rita:pw@mail.example.com?from=rita@example.com&to=rita@example.com": (
            "mailto://rita:****@mail.example.com/rita%40example.com"
        ),
        "mailto://rita:pw@example.com?to=bob@example.org,ann@example.org": (
            "mailto://rita:****@example.com/bob%40example.org/ann%40example.org"
        ),
    }
    assert {url: channels.parse(url).redacted for url in shown} == shown


LONDON = "Europe/London"


def test_quiet_hours_span_midnight_in_the_subscriptions_zone():
    at = lambda text: datetime.fromisoformat(text)
    night = {"start_hour": 22, "end_hour": 7, "timezone": LONDON}
    assert quiet.release_at(at("2026-12-01T23:30+00:00"), **night) == at("2026-12-02T07:00+00:00")
    assert quiet.release_at(at("2026-12-02T03:00+00:00"), **night) == at("2026-12-02T07:00+00:00")
    assert quiet.release_at(at("2026-12-02T07:00+00:00"), **night) is None
    assert quiet.release_at(at("2026-07-01T21:30+00:00"), **night) == at("2026-07-02T06:00+00:00")  # BST: 22:30 local
    lunch = {"start_hour": 13, "end_hour": 15, "timezone": "Asia/Tokyo"}
    assert quiet.release_at(at("2026-12-01T04:10+00:00"), **lunch) == at("2026-12-01T06:00+00:00")
    assert quiet.release_at(at("2026-12-01T06:00+00:00"), **lunch) is None
    with pytest.raises(InputError):
        quiet.checked(7, 7)
    with pytest.raises(InputError):
        quiet.zone("Mars/Olympus")


def test_quiet_hours_hold_a_warning_until_they_end_and_never_a_critical(db, ntfy):
    patient = factories.patient(db, "Bert Bloggs", timezone=LONDON, room="2")
    with db.write() as s:
        sub = subscribe_channel(
            s,
            b"test-pepper",
            hook_settings(),
            patient,
            ntfy_url(ntfy),
            preferences=Preferences(quiet_hours=(22, 7), timezone=LONDON),
        )
    night = datetime(2026, 12, 1, 23, 30, tzinfo=UTC)  # 23:30 in London
    queued = {}
    for kind in (AlertKind.WANDERING, AlertKind.FALL):
        with db.write() as s:
            alert, _ = alerts_repo.raise_alert(s, patient, factories.candidate(kind, start_at=night), now=night)
            alerts_service.notify(s, alert, hook_settings(), night)
            queued[kind] = alert.id
    due = {d.alert_id: d.next_attempt_at for d in deliveries(db, sub.id)}
    assert due[queued[AlertKind.FALL]] == night  # critical: at once
    assert due[queued[AlertKind.WANDERING]] == datetime(2026, 12, 2, 7, 0, tzinfo=UTC)  # held, not dropped


def test_quiet_hours_now_send_the_critical_and_keep_the_warning(db, ntfy):
    """The same against the wall clock, without waiting: quiet hours around this very hour."""
    patient = factories.patient(db, "Bert Bloggs")
    hour = utcnow().hour
    with db.write() as s:
        subscribe_channel(
            s,
            b"test-pepper",
            hook_settings(),
            patient,
            ntfy_url(ntfy),
            preferences=Preferences(quiet_hours=(hour, (hour + 2) % 24), timezone="UTC"),
        )
    fall(db, patient, kind=AlertKind.INACTIVITY)
    fall(db, patient)
    assert send_due(db) == 1
    assert [r["headers"]["x-priority"] for r in ntfy.received] == ["max"]
    held = [d for d in deliveries(db) if d.status == "pending"]
    assert len(held) == 1 and held[0].next_attempt_at >= utcnow() + timedelta(minutes=59)


def test_follow_ups_tell_who_acknowledged_by_name_and_role_never_the_login(client, db, home, ntfy):
    patient, _, h = home
    r = client.post(f"{V}/patients/{patient}/webhooks", headers=h["relative"], json={"url": ntfy_url(ntfy)})
    everything = r.json()["id"]
    webhook = Receiver(None).start()
    try:
        r = client.post(
            f"{V}/patients/{patient}/webhooks",
            headers=h["relative"],
            json={"url": webhook.url, "follow_ups": ["resolved"]},
        )
        webhook.secret = r.json()["secret"]
        alert_id = fall(db, patient)
        assert client.post(f"{V}/alerts/{alert_id}/acknowledge", headers=h["nurse"], json={}).status_code == 200
        assert client.post(f"{V}/alerts/{alert_id}/resolve", headers=h["nurse"], json={}).status_code == 200
        assert send_due(db) == 5  # created ×2, acknowledged to the channel only, resolved ×2
    finally:
        webhook.stop()
    pushes = [r["payload"] for r in ntfy.received]
    acknowledged = next(p for p in pushes if p["title"].startswith("Acknowledged"))
    assert acknowledged["title"] == "Acknowledged: possible fall – Bert Bloggs, room 2"
    assert "Nina Nurse (nurse) acknowledged it at " in acknowledged["message"]
    assert "Europe/London and is looking after Bert Bloggs." in acknowledged["message"]
    assert all("nina.n" not in p["message"] for p in pushes)
    assert f"Open CareWatch: {link(patient, alert_id)}" in acknowledged["message"]  # where the first message linked
    ack_push = next(r for r in ntfy.received if r["payload"] is acknowledged)
    assert ack_push["headers"].get("x-priority") is None  # in hand: normal priority
    # The webhook chose "resolved" only; its messages are signed Standard Webhooks (verified by the receiver).
    events = {(r["payload"]["type"], r["payload"]["data"].get("by")) for r in webhook.verified()}
    assert events == {("alert.created", None), ("alert.resolved", "Nina Nurse (nurse)")}
    assert {d.event_type for d in deliveries(db, everything)} == {
        EventType.ALERT_CREATED,
        EventType.ALERT_ACKNOWLEDGED,
        EventType.ALERT_RESOLVED,
    }


def test_the_relatives_list_has_the_admins_subscription_which_they_test_pause_and_delete(client, db, home, ntfy):
    patient, ids, h = home
    r = client.post(
        f"{V}/patients/{patient}/webhooks",
        headers=h["admin"],
        json={"url": ntfy_url(ntfy), "for_user_id": ids["dora.d"], "min_severity": "warning"},
    )
    sub = r.json()
    assert (sub["owner_id"], sub["created_by"]) == (ids["dora.d"], "admin")
    assert sub["owner_name"] == "relative"  # Dora has no display name: her role, never her username
    (seen,) = client.get(f"{V}/patients/{patient}/webhooks", headers=h["nurse"]).json()
    assert seen["owner_name"] == "relative"
    assert [s["id"] for s in client.get(f"{V}/webhooks", headers=h["relative"]).json()] == [sub["id"]]
    assert [s["id"] for s in client.get(f"{V}/patients/{patient}/webhooks", headers=h["relative"]).json()] == [
        sub["id"]
    ]
    assert_problem(
        client.post(
            f"{V}/patients/{patient}/webhooks",
            headers=h["relative"],
            json={"url": ntfy_url(ntfy), "for_user_id": ids["admin"]},
        ),
        403,
    )
    assert_problem(
        client.post(
            f"{V}/patients/{patient}/webhooks",
            headers=h["admin"],
            json={"url": ntfy_url(ntfy), "for_user_id": ids["nina.n"]},
        ),
        422,
    )
    assert client.post(f"{V}/webhooks/{sub['id']}/test", headers=h["relative"]).status_code == 202
    assert send_due(db) == 1 and ntfy.received[0]["payload"]["title"] == "CareWatch test message"
    assert_problem(client.post(f"{V}/webhooks/{sub['id']}/secret", headers=h["relative"], json={}), 409)

    fall(db, patient)  # queued, then paused before it is sent: dropped
    r = client.patch(f"{V}/webhooks/{sub['id']}", headers=h["relative"], json={"paused": True})
    assert r.status_code == 200 and r.json()["paused"] is True
    fall(db, patient, kind=AlertKind.WANDERING)  # paused: not queued
    assert send_due(db) == 0 and len(ntfy.received) == 1
    assert [d.status for d in deliveries(db, sub["id"])] == ["succeeded", "cancelled"]
    r = client.patch(
        f"{V}/webhooks/{sub['id']}",
        headers=h["relative"],
        json={"paused": False, "quiet_hours": {"start_hour": 22, "end_hour": 7}, "follow_ups": []},
    )
    assert (r.json()["paused"], r.json()["quiet_hours"], r.json()["follow_ups"]) == (
        False,
        {"start_hour": 22, "end_hour": 7},
        [],
    )
    assert r.json()["timezone"] == LONDON  # the patient's, as none was given
    assert (
        client.patch(f"{V}/webhooks/{sub['id']}", headers=h["relative"], json={"quiet_hours": None}).json()[
            "quiet_hours"
        ]
        is None
    )
    assert_problem(client.patch(f"{V}/webhooks/{sub['id']}", headers=h["nurse"], json={"paused": True}), 403)
    assert_problem(
        client.patch(f"{V}/webhooks/{sub['id']}", headers=h["relative"], json={"timezone": "Nowhere/Else"}), 422
    )
    assert client.delete(f"{V}/webhooks/{sub['id']}", headers=h["relative"]).status_code == 204
    assert client.get(f"{V}/webhooks", headers=h["relative"]).json() == []


def test_migration_gives_existing_subscriptions_their_owner(tmp_path):
    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    migrate.upgrade(url, "0011")
    db = Database(url)
    before = sa.table(  # the table as 0011 left it
        "webhook_subscriptions",
        *(sa.column(name) for name in ("patient_id", "url", "kinds", "min_severity", "secret_nonce")),
        *(sa.column(name) for name in ("secret_ciphertext", "description", "created_by", "created_at")),
    )
    try:
        with db.write() as s:
            patient = patients_repo.create_patient(s, "Ada").id
            user = accounts_repo.create_user(s, "dora", "x", "relative").id
            for created_by in ("dora", "cli", "gone"):
                s.execute(
                    before.insert().values(
                        patient_id=patient,
                        url="http://x.org/",
                        kinds="[]",
                        min_severity="info",
                        secret_nonce=b"n",
                        secret_ciphertext=b"c",
                        description="",
                        created_by=created_by,
                        created_at=T0,
                    )
                )
        migrate.upgrade(url)
        with db.session() as s:
            rows = {r.created_by: r for r in s.scalars(select(WebhookSubscription))}
            assert (rows["dora"].owner_id, rows["cli"].owner_id, rows["gone"].owner_id) == (user, None, None)
            assert rows["gone"].disabled_reason == "access revoked: its owner's account no longer exists"
            assert rows["dora"].disabled_at is None and rows["cli"].disabled_at is None
            assert rows["dora"].follow_ups == ["withdrawn", "escalated", "updated"]  # 0015: updates of an incident
            assert rows["dora"].channel == "webhook"
    finally:
        db.dispose()


def test_every_follow_up_in_plain_words(db):
    patient = factories.patient(db, "Bert Bloggs", timezone=LONDON, room="2")
    with db.write() as s:
        alert, _ = alerts_repo.raise_alert(s, patient, factories.candidate(AlertKind.FALL), now=T0)
        facts = message.patient_facts(s, patient)
    words = lambda event, minutes=0, by=None: message.alert_message(
        alert, facts, event, at=T0 + timedelta(minutes=minutes), by=by, link="L"
    )
    renotified = words(EventType.ALERT_RENOTIFIED, 5)
    assert renotified.title == "Urgent, still not acknowledged: possible fall – Bert Bloggs, room 2"
    assert "Nobody has acknowledged it after 5 minutes, so all staff on duty have now been alerted." in renotified.text
    assert "the care home's managers have now been alerted" in words(EventType.ALERT_ESCALATED, 10).text
    resolved = words(EventType.ALERT_RESOLVED, 30)
    assert resolved.title == "Resolved: possible fall – Bert Bloggs, room 2"
    assert "CareWatch closed it automatically at 10:30 Europe/London" in resolved.text
    assert "A nurse marked it resolved at 10:30 Europe/London." in words(EventType.ALERT_RESOLVED, 30, "a nurse").text
    withdrawn = words(EventType.ALERT_WITHDRAWN, 60)
    assert withdrawn.title == "Withdrawn: possible fall – Bert Bloggs, room 2"
    assert "Please disregard it: the board was not Bert Bloggs's at that time" in withdrawn.text
    assert message.urgency(EventType.ALERT_ACKNOWLEDGED, Severity.CRITICAL) == "normal"
    assert message.urgency(EventType.ALERT_CREATED, Severity.WARNING) == "high"


def test_cli_subscribes_an_apprise_channel_stored_encrypted(db, env_database, monkeypatch, capsys):
    from carewatch.cli import main

    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")
    patient = factories.patient(db, "Ada")
    url = "ntfy://relative:s3cret-token@127.0.0.1:8090/ada-alerts"
    assert main(["webhook-subscribe", "--patient", str(patient), "--url", url, "--kinds", "fall"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("subscription ") and "stored encrypted" in out and "s3cret-token" not in out
    with db.session() as s:
        (sub,) = s.scalars(select(WebhookSubscription))
        assert "s3cret-token" not in sub.url and sub.kinds == ["fall"]
        assert b"s3cret-token" not in sub.secret_ciphertext
