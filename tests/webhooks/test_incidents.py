"""One incident, one thread: a fall, the board silent after it, nobody acknowledging for ten minutes, the
board still silent past the offline threshold.  Before, that was five messages to the relative (the fall,
"no signal after fall", "still not acknowledged", "managers alerted", "the board has stopped sending") and
three alerts for the nurses.  Now the silence joins the fall's incident, the incident escalates once, the
offline rule leaves a silence that has its alarm alone, one acknowledgement takes the whole incident, and
each recipient hears what matters to them: the relative's e-mails are one thread (the fall, the update,
the acknowledgement), the admin's channel also hears the escalation steps, once each, and a signed webhook
gets every alert with its incident id.  Real parts: SQLite, an SMTP server (aiosmtpd), ntfy and webhook
receivers on loopback, the worker's dispatcher and its offline check; times given, never waited for."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import select, update

from carewatch.alerts import repository as alerts_repo
from carewatch.alerts import service as alerts_service
from carewatch.alerts import tasks
from carewatch.alerts.enums import AlertKind, AlertStatus, EscalationTier, SilenceVerdict
from carewatch.alerts.models import Alert
from carewatch.alerts.settings import AlertSettings
from carewatch.devices.models import Device
from carewatch.patients import repository as patients_repo
from carewatch.settings import get_settings
from carewatch.store.models import utcnow
from carewatch.webhooks.delivery import Dispatcher
from carewatch.webhooks.enums import EventType
from carewatch.webhooks.listen import Receiver
from carewatch.webhooks.models import WebhookDelivery
from carewatch.webhooks.service import Preferences, subscribe, subscribe_channel, subscribe_email
from carewatch.windows.repository import WornBoard
from carewatch.worker.loop import Worker
from tests.support import factories
from tests.support.api import make_user
from tests.support.worker import fast_settings, hook_settings
from tests.webhooks.test_channels import ntfy_url
from tests.webhooks.test_email import DORA, relay_of


@pytest.fixture
def receivers():
    ntfy = Receiver(None, status=200).start()
    hook = Receiver("placeholder").start()
    yield ntfy, hook
    ntfy.stop()
    hook.stop()


def test_a_fall_and_its_silence_are_one_incident_one_thread_one_escalation(db, smtp_sink, receivers):
    ntfy, hook = receivers
    pepper = get_settings().pepper
    settings = hook_settings(mail=relay_of(smtp_sink))
    patient = factories.patient(db, "Bert Bloggs", timezone="Europe/London", room="2")
    dora, admin = make_user(db, "dora.d", "relative"), make_user(db, "admin", "admin")
    with db.write() as s:
        patients_repo.link_relative(s, patient, dora, "daughter")
        subscribe_email(  # follow-ups: what matters to a relative (no staff escalation steps)
            s,
            pepper=pepper,
            settings=settings,
            patient_id=patient,
            address=DORA,
            preferences=Preferences(owner_id=dora),
            confirmed=True,
        )
        subscribe_channel(s, pepper, settings, patient, ntfy_url(ntfy), preferences=Preferences(owner_id=admin))
        _, hook.secret = subscribe(s, pepper, settings, patient, hook.url)
    device = factories.board(db, worn_by=patient, since=utcnow() - timedelta(hours=2))
    last_frame = utcnow().replace(microsecond=0) - timedelta(minutes=17)
    with db.write() as s:
        s.get(Device, device).last_frame_at = last_frame
        fall, _ = alerts_service.raise_and_notify(
            s, patient, factories.candidate(AlertKind.FALL, start_at=last_frame - timedelta(seconds=20)), settings
        )
        fall_id, raised_at = fall.id, fall.created_at

    board = WornBoard(patient, device, "CW-SILENT", last_frame, last_frame - timedelta(hours=1))
    with db.write() as s:
        verdict = tasks.watch_silence(
            s, board=board, now=raised_at + timedelta(seconds=30), webhooks=settings, impact_before=lambda: None
        )
    assert verdict == SilenceVerdict.RAISED
    for minutes in (5, 10):  # nobody acknowledges: all staff, then the managers; the incident once each
        with db.write() as s:
            steps = tasks.escalate_due(
                s, now=raised_at + timedelta(minutes=minutes, seconds=31), settings=AlertSettings(), webhooks=settings
            )
        assert steps == 1, minutes
    worker = Worker(db, pepper, fast_settings(), settings)
    assert worker.check_offline() == 0  # silent 17 min, past offline_after_s: but this silence has its alarm

    with db.session() as s:
        alerts = list(s.scalars(select(Alert).where(Alert.patient_id == patient).order_by(Alert.id)))
    assert [(a.kind, a.incident_id) for a in alerts] == [
        (AlertKind.FALL, fall_id),
        (AlertKind.NO_SIGNAL_AFTER_FALL, fall_id),
    ]
    assert {a.escalation_level for a in alerts} == {EscalationTier.ADMINS}  # the silence came along
    with db.session() as s:  # the API shows staff which incident each alert is of
        assert [a.incident_id for a in alerts_service.describe(s, alerts)] == [fall_id, fall_id]
    with db.write() as s:  # the nurse acknowledges the fall: the incident, in one go
        alerts_service.acknowledge(s, alert_id=fall_id, actor="nina", note="on my way")
    with db.session() as s:
        assert {s.get(Alert, a.id).status for a in alerts} == {AlertStatus.ACKNOWLEDGED}
        (trail_note,) = [
            e.details["note"] for e in alerts_repo.audit_trail(s, alerts[1].id) if e.action == "acknowledged"
        ]
        assert trail_note == f"with alert {fall_id} of the same incident: on my way"

    with db.write() as s:  # the escalation steps were queued at the times given: send everything now
        s.execute(update(WebhookDelivery).values(next_attempt_at=utcnow()))
    dispatcher = Dispatcher(db, pepper, settings)
    try:
        while dispatcher.run_once():
            pass
    finally:
        dispatcher.close()

    # the relative: one thread of three e-mails, no escalation notices, no "stopped sending" (sent at once,
    # so they may arrive in any order)
    (first,) = [m for m in smtp_sink.inbox if m["In-Reply-To"] is None]
    assert first["Subject"] == "Urgent: possible fall – Bert Bloggs, room 2"
    thread = first["Message-ID"]
    replies = {m.get_content().split(":")[0]: m for m in smtp_sink.inbox if m is not first}
    assert sorted(replies) == ["Acknowledged", "Urgent, update"]
    for reply in replies.values():
        assert reply["Subject"] == "Re: Urgent: possible fall – Bert Bloggs, room 2"
        assert (reply["In-Reply-To"], reply["References"]) == (thread, thread)
    news = replies["Urgent, update"].get_content()
    assert news.startswith("Urgent, update: no signal from the board after a fall – Bert Bloggs, room 2")
    assert "This follows the possible fall at " in news
    assert len(smtp_sink.inbox) == 3 and len({m["Message-ID"] for m in smtp_sink.inbox}) == 3

    # the admin's channel: the same news with the escalation steps, each once
    titles = sorted(r["payload"]["title"] for r in ntfy.received)
    assert titles == [
        "Acknowledged: possible fall – Bert Bloggs, room 2",
        "Urgent, escalated: possible fall – Bert Bloggs, room 2",
        "Urgent, still not acknowledged: possible fall – Bert Bloggs, room 2",
        "Urgent, update: no signal from the board after a fall – Bert Bloggs, room 2",
        "Urgent: possible fall – Bert Bloggs, room 2",
    ]

    # a system's webhook: every alert and every step of each, signed, each naming the incident
    events = [(r["payload"]["type"], r["payload"]["data"]["alert_id"]) for r in hook.verified()]
    silence_id = alerts[1].id
    assert sorted(events) == sorted(
        [
            (EventType.ALERT_CREATED, fall_id),
            (EventType.ALERT_CREATED, silence_id),
            (EventType.ALERT_RENOTIFIED, fall_id),
            (EventType.ALERT_ESCALATED, fall_id),
            (EventType.ALERT_ACKNOWLEDGED, fall_id),
            (EventType.ALERT_ACKNOWLEDGED, silence_id),
        ]
    )
    assert {r["payload"]["data"]["incident_id"] for r in hook.verified()} == {fall_id}
