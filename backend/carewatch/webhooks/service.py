"""Subscriptions (webhooks and notification channels): create, change, pause, rotate the secret, send a
test message, queue an alert's messages and follow-ups, revoke on lost access.

:func:`subscribe`, :func:`subscribe_channel`, :func:`rotate_secret`, :func:`send_test`,
:func:`notify_alert`, :func:`queue_follow_ups` and :func:`revoke_subscriptions` work inside their
caller's transaction (the CLI, the demo, the benches and other domains' services call them too); the
functions after them are what the endpoints call, and each commits its own.  A subscription has an
owner, whose access to the patient governs delivery: relatives manage the ones they own (an admin may
make one for them), admins manage all, nurses read them (a change by a nurse is a
:class:`~carewatch.errors.ForbiddenError`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts.enums import Role
from carewatch.accounts.service import Principal
from carewatch.alerts import repository as alerts_repo
from carewatch.alerts.enums import AlertKind, Severity
from carewatch.alerts.models import Alert
from carewatch.alerts.visibility import STAFF
from carewatch.errors import ConflictError, ForbiddenError, InputError, NotFoundError, ThrottledError
from carewatch.limits import service as limits_service
from carewatch.limits.enums import LimitKind
from carewatch.limits.settings import LimitSettings
from carewatch.patients import repository as patients_repo
from carewatch.store.models import utcnow
from carewatch.webhooks import channels, message, payload, quiet, relay, secrets, tokens, visibility
from carewatch.webhooks import repository as webhooks_repo
from carewatch.webhooks.enums import STAFF_ONLY, Channel, EventType, FollowUp, LinkOutcome, TokenPurpose
from carewatch.webhooks.models import WebhookDelivery, WebhookSubscription
from carewatch.webhooks.schemas import AttemptOut, QuietHours, SubscriptionOut, SubscriptionUpdate
from carewatch.webhooks.settings import WebhookSettings
from carewatch.webhooks.targets import check_target


@dataclass(frozen=True)
class Preferences:
    """What a subscription wants beyond its URL: alert filters, follow-ups, quiet hours and its owner."""

    kinds: tuple[str, ...] = ()
    min_severity: str = Severity.INFO
    follow_ups: tuple[str, ...] | None = None
    """None: what matters to the owner (:func:`follow_ups_for`)."""
    quiet_hours: tuple[int, int] | None = None
    timezone: str | None = None
    """Of the quiet hours; None: the patient's."""
    owner_id: int | None = None
    """None: the site's operator (CLI, demo)."""
    description: str = ""


def _checked_kinds(kinds: Sequence[str]) -> list[str]:
    unknown = [k for k in kinds if k not in tuple(AlertKind)]
    if unknown:
        raise InputError(f"unknown alert kinds {unknown}; choose from {', '.join(AlertKind)}", field="kinds")
    return list(kinds)


def follow_ups_for(session: Session, owner_id: int | None) -> list[str]:
    """The follow-ups a subscription of ``owner_id`` gets unless it chooses: a relative everything but the
    staff's escalation steps (reminders while nobody has acknowledged, managers alerted), an admin or the
    operator everything."""
    owner = None if owner_id is None else accounts_repo.get_user(session, owner_id)
    relative = owner is not None and owner.role == Role.RELATIVE
    return [f for f in FollowUp if not (relative and f in STAFF_ONLY)]


def _checked_follow_ups(follow_ups: Sequence[str]) -> list[str]:
    unknown = [f for f in follow_ups if f not in tuple(FollowUp)]
    if unknown:
        raise InputError(f"unknown follow-ups {unknown}; choose from {', '.join(FollowUp)}", field="follow_ups")
    order = list(FollowUp)
    return sorted(set(follow_ups), key=lambda f: order.index(FollowUp(f)))


def _add(
    session: Session,
    patient_id: int,
    url: str,
    channel: Channel,
    sealed: tuple[bytes, bytes],
    preferences: Preferences,
    created_by: str,
) -> WebhookSubscription:
    if preferences.quiet_hours is not None:
        quiet.checked(*preferences.quiet_hours)
    patient = patients_repo.get_patient(session, patient_id)
    timezone = preferences.timezone or (patient.timezone if patient else "UTC")
    quiet.zone(timezone)
    return webhooks_repo.add_subscription(
        session,
        patient_id,
        url,
        channel=channel,
        owner_id=preferences.owner_id,
        kinds=_checked_kinds(preferences.kinds),
        min_severity=preferences.min_severity,
        follow_ups=(
            follow_ups_for(session, preferences.owner_id)
            if preferences.follow_ups is None
            else _checked_follow_ups(preferences.follow_ups)
        ),
        timezone=timezone,
        quiet_hours=preferences.quiet_hours,
        secret_nonce=sealed[0],
        secret_ciphertext=sealed[1],
        description=preferences.description,
        created_by=created_by,
    )


def subscribe(
    session: Session,
    pepper: bytes,
    settings: WebhookSettings,
    patient_id: int,
    url: str,
    *,
    kinds: list[str] | None = None,
    min_severity: Severity = Severity.INFO,
    description: str = "",
    created_by: str = "",
    preferences: Preferences | None = None,
) -> tuple[WebhookSubscription, str]:
    """A new webhook subscription and its ``whsec_…`` secret (returned here only); the URL is stored
    normalised.  ``preferences`` (when given) replace ``kinds``, ``min_severity`` and ``description``."""
    url = check_target(url, allow_private=settings.allow_private_targets)
    prefs = preferences or Preferences(tuple(kinds or ()), min_severity, description=description)
    secret = secrets.new_secret()
    sub = _add(session, patient_id, url, Channel.WEBHOOK, secrets.encrypt(pepper, secret), prefs, created_by)
    return sub, secret


def subscribe_channel(
    session: Session,
    pepper: bytes,
    settings: WebhookSettings,
    patient_id: int,
    url: str,
    *,
    preferences: Preferences,
    created_by: str = "",
) -> WebhookSubscription:
    """A new notification channel (an Apprise URL, checked like a webhook's target): stored encrypted,
    shown redacted."""
    channel = channels.check(
        url, allow_private=settings.allow_private_targets, allow_unchecked=settings.allow_unchecked_channels
    )
    sealed = secrets.encrypt(pepper, channel.url, secrets.CHANNEL_URL)
    return _add(session, patient_id, channel.redacted, Channel.APPRISE, sealed, preferences, created_by)


def subscribe_email(
    session: Session,
    *,
    pepper: bytes,
    settings: WebhookSettings,
    patient_id: int,
    address: str,
    preferences: Preferences,
    created_by: str = "",
    confirmed: bool = False,
) -> WebhookSubscription:
    """A new e-mail subscription to ``address`` through the site's mail relay, and the confirmation e-mail
    to it (no alert goes to the address before its owner follows that e-mail's link); ``confirmed``: the
    operator vouches for the address (the demo's sink), so no confirmation is asked.  :class:`ConflictError`
    when the site has no relay."""
    _mail_relay_set(settings)
    address = relay.checked_address(address)
    sealed = secrets.encrypt(pepper, tokens.new_key(), secrets.EMAIL_LINK_KEY)
    sub = _add(session, patient_id, f"mailto:{address}", Channel.EMAIL, sealed, preferences, created_by)
    sub.email = address
    if confirmed:
        sub.confirmed_at = utcnow()
    else:
        request_confirmation(session, pepper=pepper, settings=settings, sub=sub)
    return sub


def _mail_relay_set(settings: WebhookSettings) -> None:
    if not settings.mail.configured:
        raise ConflictError(
            "e-mail is not set up at this care home: the administrator sets the mail relay (CAREWATCH_MAIL_HOST)"
        )


def _link_key(pepper: bytes, sub: WebhookSubscription) -> str:
    return secrets.decrypt(pepper, sub.secret_nonce, sub.secret_ciphertext, secrets.EMAIL_LINK_KEY)


def email_link(settings: WebhookSettings, purpose: TokenPurpose, token: str) -> str:
    """The link of an e-mail that confirms or unsubscribes: a page of the API, no login needed."""
    return f"{settings.dashboard_url.rstrip('/')}/api/v1/email/{purpose}?token={token}"


def unsubscribe_link(pepper: bytes, settings: WebhookSettings, sub: WebhookSubscription) -> str:
    """The one-click unsubscribe link of every e-mail of ``sub`` (it does not expire)."""
    assert sub.email is not None  # an e-mail subscription's
    token = tokens.make(_link_key(pepper, sub), TokenPurpose.UNSUBSCRIBE, subscription_id=sub.id, address=sub.email)
    return email_link(settings, TokenPurpose.UNSUBSCRIBE, token)


def request_confirmation(
    session: Session, *, pepper: bytes, settings: WebhookSettings, sub: WebhookSubscription, now: datetime | None = None
) -> int:
    """Queue the confirmation e-mail of ``sub`` now, with a link that works for ``mail.confirm_ttl_s``;
    the links of earlier confirmation e-mails stop working.  Returns the delivery id."""
    assert sub.email is not None  # an e-mail subscription's
    now = now or utcnow()
    sub.confirmed_at, sub.confirmation_sent_at = None, now
    expires_at = now + timedelta(seconds=settings.mail.confirm_ttl_s)
    token = tokens.make(
        _link_key(pepper, sub),
        TokenPurpose.CONFIRM,
        subscription_id=sub.id,
        address=sub.email,
        expires_at=expires_at,
        sent_at=now,
    )
    link = email_link(settings, TokenPurpose.CONFIRM, token)
    patient = message.patient_facts(session, sub.patient_id)
    words = message.message_of_confirmation(patient, address=sub.email, link=link, expires_at=expires_at)
    data = payload.confirmation_data(sub.id, sub.patient_id, words, link=link, expires_at=expires_at)
    body = payload.body(EventType.EMAIL_CONFIRMATION, data, now)
    return webhooks_repo.add_delivery(session, sub.id, None, EventType.EMAIL_CONFIRMATION, body, now).id


def _from_link(session: Session, pepper: bytes, text: str, purpose: TokenPurpose) -> WebhookSubscription | None:
    """The e-mail subscription whose link ``text`` is (its MAC checked, not its expiry), or None."""
    token = tokens.parse(text)
    if token is None or token.purpose != purpose:
        return None
    sub = webhooks_repo.get_subscription(session, token.subscription_id)
    if sub is None or sub.channel != Channel.EMAIL or sub.email is None:
        return None
    sent_at = sub.confirmation_sent_at if purpose == TokenPurpose.CONFIRM else None
    if purpose == TokenPurpose.CONFIRM and sent_at is None:
        return None
    return sub if tokens.valid(_link_key(pepper, sub), token, address=sub.email, sent_at=sent_at) else None


def rotate_secret(
    session: Session, pepper: bytes, sub: WebhookSubscription, *, overlap_s: float, now: datetime | None = None
) -> str:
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
    """Queue a ``webhook.test`` message to the subscription now (never held by quiet hours); returns the
    delivery id."""
    sub = session.get(WebhookSubscription, subscription_id)
    if sub is None:
        raise InputError("no such subscription", field="subscription_id")
    patient = message.patient_facts(session, sub.patient_id)
    data = payload.test_data(sub.id, sub.patient_id, message.message_of_test(patient))
    now = utcnow()
    return webhooks_repo.add_delivery(
        session, sub.id, None, EventType.TEST, payload.body(EventType.TEST, data, now), now
    ).id


def _queue(
    session: Session, sub: WebhookSubscription, alert: Alert, event: EventType, data: dict[str, Any], now: datetime
) -> WebhookDelivery:
    """Queue ``event`` of ``alert`` to ``sub``: due now, or at the end of the subscription's quiet hours
    unless the alert is critical.  The body is fixed here and sent byte for byte on every attempt."""
    due = now
    if alert.severity != Severity.CRITICAL and sub.quiet_start_hour is not None and sub.quiet_end_hour is not None:
        due = (
            quiet.release_at(now, start_hour=sub.quiet_start_hour, end_hour=sub.quiet_end_hour, timezone=sub.timezone)
            or now
        )
    return webhooks_repo.add_delivery(session, sub.id, alert.id, event, payload.body(event, data, now), due)


def _root(session: Session, alert: Alert) -> Alert:
    """The first alert of ``alert``'s incident (``alert`` itself for the first)."""
    if alert.incident_id is None or alert.incident_id == alert.id:
        return alert
    return alerts_repo.get_alert(session, alert.incident_id) or alert


def _incident_title(root: Alert, patient: message.PatientFacts) -> str:
    """The title of an incident's first message: the subject its e-mail thread keeps."""
    return message.alert_message(root, patient, EventType.ALERT_CREATED, at=root.created_at, by=None, link="").title


def notify_alert(session: Session, *, alert: Alert, dashboard_url: str, now: datetime) -> int:
    """Queue the news of a new alert to every subscription that wants it; returns how many.  The caller
    decides whether the alert is one to notify (audience, snoozes).

    The first alert of an incident is ``alert.created``.  A later alert of it (no signal after the fall)
    is ``incident.updated`` to a person (an e-mail or a channel) already told of the incident, one message in
    the same thread, if they want updates; a webhook (a system that keeps every alert) and anyone not told
    of the incident yet get it as ``alert.created``, with its ``incident_id``."""
    subs = webhooks_repo.matching_subscriptions(session, alert)
    if not subs:
        return 0
    patient = message.patient_facts(session, alert.patient_id)
    link = payload.dashboard_link(dashboard_url, alert)
    root = _root(session, alert)
    told = set() if root is alert else webhooks_repo.told_of_incident(session, root.id)
    title = _incident_title(root, patient)
    queued = 0
    for sub in subs:
        event = EventType.ALERT_CREATED
        if sub.id in told and sub.channel != Channel.WEBHOOK:
            if FollowUp.UPDATED not in sub.follow_ups:
                continue
            event = EventType.INCIDENT_UPDATED
        text = message.alert_message(alert, patient, event, at=now, by=None, link=link, root=root)
        _queue(
            session, sub, alert, event, payload.alert_data(alert, patient, text, link=link, incident_title=title), now
        )
        queued += 1
    return queued


def queue_follow_ups(
    session: Session,
    *,
    alert: Alert,
    event: EventType,
    now: datetime,
    actor: str,
    dashboard_url: str | None = None,
    also: Sequence[Alert] = (),
) -> int:
    """Queue the follow-up ``event`` of ``alert`` (acknowledged, resolved, withdrawn, re-notified or
    escalated; ``actor``: who did it, a username or ``system``) to the subscriptions it was sent to that
    chose that follow-up; returns how many.  ``also``: the other alerts of its incident the same step was
    taken for (acknowledged with it): a webhook hears of each, a person once per incident (of the first of
    them they were told of).  Without ``dashboard_url`` a follow-up links where the subscription's first
    message of the alert linked: acknowledging and resolving have no site settings at hand."""
    patient = message.patient_facts(session, alert.patient_id)
    by = message.actor_words(session, actor)
    root = _root(session, alert)
    title = _incident_title(root, patient)
    done: set[int] = set()  # the people told of this step already
    queued = 0
    for each in (alert, *also):
        for sub in webhooks_repo.follow_up_subscriptions(session, each.id, event):
            if sub.id in done:
                continue
            if sub.channel != Channel.WEBHOOK:
                done.add(sub.id)
            link = (
                payload.dashboard_link(dashboard_url, each)
                if dashboard_url is not None
                else payload.link_of(webhooks_repo.first_body(session, sub.id, each.id))
            )
            text = message.alert_message(each, patient, event, at=now, by=by, link=link, root=root)
            data = payload.alert_data(each, patient, text, link=link, by=by, incident_title=title)
            _queue(session, sub, each, event, data, now)
            queued += 1
    return queued


def revoke_subscriptions(session: Session, *, user_id: int, reason: str, patient_id: int | None = None) -> int:
    """Disable the live subscriptions ``user_id`` owns (of one patient, or all) that they may no longer
    receive, and cancel their pending deliveries: in the transaction that took the access away."""
    return webhooks_repo.revoke_subscriptions(session, user_id, reason, patient_id=patient_id)


# --- what the endpoints call --------------------------------------------------------------------

MAX_DELIVERIES = 1000


@dataclass(frozen=True)
class NewSecret:
    """A subscription and its new ``whsec_…`` signing secret (shown this once; None for a channel)."""

    subscription: WebhookSubscription
    secret: str | None


@dataclass(frozen=True)
class DeliveryLog:
    """A delivery and every attempt at it, oldest attempt first, as the viewer may read them
    (:mod:`carewatch.webhooks.visibility`)."""

    delivery: WebhookDelivery
    attempts: list[AttemptOut]


def describe_all(session: Session, subs: Sequence[WebhookSubscription], *, viewer: Principal) -> list[SubscriptionOut]:
    """Subscriptions as ``viewer`` sees them: quiet hours as one object, the owner by name (never username);
    staff read who made each by login name, a relative reads their own name or ``care staff``, since a
    login name shown to a relative tells a password guesser which account to try."""
    owners = accounts_repo.users_by_id(session, (s.owner_id for s in subs if s.owner_id is not None))
    out = []
    for sub in subs:
        hours = (
            None
            if sub.quiet_start_hour is None or sub.quiet_end_hour is None
            else QuietHours(start_hour=sub.quiet_start_hour, end_hour=sub.quiet_end_hour)
        )
        owner = owners.get(sub.owner_id) if sub.owner_id is not None else None
        name = None if owner is None else (owner.display_name or owner.role)
        made_by = sub.created_by
        if not viewer.is_staff:
            made_by = (name or STAFF) if sub.created_by == viewer.username else STAFF
        out.append(
            SubscriptionOut.model_validate(sub).model_copy(
                update={"quiet_hours": hours, "owner_name": name, "created_by": made_by}
            )
        )
    return out


def describe(session: Session, sub: WebhookSubscription, *, viewer: Principal) -> SubscriptionOut:
    return describe_all(session, [sub], viewer=viewer)[0]


def _may_manage(viewer: Principal) -> None:
    if viewer.role == Role.NURSE:
        raise ForbiddenError("nurses can read subscriptions, not change them")


def _may_use(session: Session, sub: WebhookSubscription, viewer: Principal) -> None:
    """A change other than deleting needs the owner's access to the patient (a relative's own, now)."""
    _may_manage(viewer)
    if not viewer.is_staff and not patients_repo.is_linked(session, sub.patient_id, viewer.id):
        raise ConflictError("you may no longer see this patient: delete the subscription, or ask to be linked again")


def visible_subscription(session: Session, *, subscription_id: int, viewer: Principal) -> WebhookSubscription:
    """The subscription if ``viewer`` may see it (staff: every one; a relative: those they own, also of a
    patient they were unlinked from, so that they see why it stopped and can delete it);
    :class:`NotFoundError` otherwise."""
    sub = webhooks_repo.get_subscription(session, subscription_id)
    if sub is None or (not viewer.is_staff and sub.owner_id != viewer.id):
        raise NotFoundError("no such subscription")
    return sub


def visible_subscriptions(session: Session, *, viewer: Principal) -> list[WebhookSubscription]:
    """Every subscription ``viewer`` may see: staff all, a relative those they own (whoever made them)."""
    return webhooks_repo.subscriptions(session, None, None if viewer.is_staff else viewer.id)


def subscriptions_of_patient(session: Session, *, patient_id: int, viewer: Principal) -> list[WebhookSubscription]:
    """The subscriptions of a patient ``viewer`` may see (a relative: those they own)."""
    return webhooks_repo.subscriptions(session, [patient_id], None if viewer.is_staff else viewer.id)


def _owner(session: Session, *, patient_id: int, for_user_id: int | None, viewer: Principal) -> int:
    """Who owns a subscription ``viewer`` makes: themselves, or (an admin's choice) a relative linked to the
    patient or another admin."""
    if for_user_id is None or for_user_id == viewer.id:
        return viewer.id
    if viewer.role != Role.ADMIN:
        raise ForbiddenError("only admins make subscriptions for someone else")
    user = accounts_repo.get_user(session, for_user_id)
    if user is None or user.disabled_at is not None:
        raise InputError("no such enabled user", field="for_user_id")
    if not (
        user.role == Role.ADMIN
        or (user.role == Role.RELATIVE and patients_repo.is_linked(session, patient_id, user.id))
    ):
        raise InputError("the owner must be a relative linked to the patient, or an admin", field="for_user_id")
    return user.id


def create_subscription(
    session: Session,
    *,
    pepper: bytes,
    settings: WebhookSettings,
    patient_id: int,
    url: str | None,
    email: str | None = None,
    preferences: Preferences,
    for_user_id: int | None,
    viewer: Principal,
) -> NewSecret:
    """Subscribe ``url`` (a webhook, or an Apprise URL: a channel) or the address ``email`` (through the
    site's mail relay, once confirmed) to the patient's alerts, made by ``viewer`` (who may see the
    patient) for themselves or, an admin, for ``for_user_id``."""
    _may_manage(viewer)
    owner_id = _owner(session, patient_id=patient_id, for_user_id=for_user_id, viewer=viewer)
    prefs = replace(preferences, owner_id=owner_id)
    new: NewSecret
    try:
        if url is None:
            if email is None:
                raise InputError("enter the e-mail address to send the alerts to", field="email")
            sub = subscribe_email(
                session,
                pepper=pepper,
                settings=settings,
                patient_id=patient_id,
                address=email,
                preferences=prefs,
                created_by=viewer.username,
            )
            new = NewSecret(sub, None)
        elif email is not None:
            raise InputError("give an e-mail address or a URL, not both", field="email")
        elif channels.is_channel_url(url):
            sub = subscribe_channel(
                session, pepper, settings, patient_id, url, preferences=prefs, created_by=viewer.username
            )
            new = NewSecret(sub, None)
        else:
            new = NewSecret(
                *subscribe(session, pepper, settings, patient_id, url, preferences=prefs, created_by=viewer.username)
            )
    except ValueError as exc:  # urlsplit: bad port, bad IPv6 literal
        if isinstance(exc, InputError):
            raise
        raise InputError(f"not a valid URL: {exc}", field="url") from None
    session.commit()
    return new


def update_subscription(
    session: Session,
    *,
    pepper: bytes,
    settings: WebhookSettings,
    subscription_id: int,
    changes: SubscriptionUpdate,
    viewer: Principal,
) -> WebhookSubscription:
    """Apply ``changes`` to a subscription ``viewer`` may manage.  Pausing drops the messages not sent yet
    (a paused subscription is sent nothing new; unpaused, it does not catch up).  Re-enabling one that
    was disabled needs its owner's access to the patient: a relative linked again re-enables theirs; an
    address that was unsubscribed gets a new confirmation e-mail, and nothing else until it is confirmed."""
    sub = visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    _may_use(session, sub, viewer)
    now = utcnow()
    if changes.enabled and sub.disabled_at is not None:
        if not webhooks_repo.owner_may_receive(session, sub):
            raise ConflictError("its owner may not see the patient: it stays disabled")
        sub.disabled_at = sub.disabled_reason = sub.failing_since = None
        if sub.channel == Channel.EMAIL and sub.confirmed_at is None:
            _mail_relay_set(settings)
            request_confirmation(session, pepper=pepper, settings=settings, sub=sub, now=now)
    if changes.description is not None:
        sub.description = changes.description
    if changes.kinds is not None:
        sub.kinds = _checked_kinds(changes.kinds)
    if changes.min_severity is not None:
        sub.min_severity = changes.min_severity
    if changes.follow_ups is not None:
        sub.follow_ups = _checked_follow_ups(changes.follow_ups)
    if changes.timezone is not None:
        quiet.zone(changes.timezone)
        sub.timezone = changes.timezone
    if "quiet_hours" in changes.model_fields_set:
        hours = changes.quiet_hours
        sub.quiet_start_hour, sub.quiet_end_hour = (
            (None, None) if hours is None else quiet.checked(hours.start_hour, hours.end_hour)
        )
    if changes.paused is not None:
        if changes.paused and not sub.paused:
            webhooks_repo.cancel_in_flight(session, sub.id, now)
        sub.paused = changes.paused
    session.commit()
    return sub


def delete_subscription(session: Session, *, subscription_id: int, viewer: Principal) -> None:
    """Delete a subscription and its delivery log (a relative: one they own, even after their access ended)."""
    visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    _may_manage(viewer)
    webhooks_repo.delete_subscription(session, subscription_id)
    session.commit()


def delete_subscriptions_created_by(session: Session, *, created_by: str) -> int:
    """Delete every subscription a tool made under its name (``created_by``), with their delivery logs."""
    subs = webhooks_repo.subscriptions_created_by(session, created_by)
    for sub in subs:
        webhooks_repo.delete_subscription(session, sub.id)
    return len(subs)


def new_secret(
    session: Session, *, pepper: bytes, subscription_id: int, overlap_s: float, viewer: Principal
) -> NewSecret:
    """:func:`rotate_secret` of a webhook ``viewer`` may manage (a channel has no signing secret:
    :class:`ConflictError`)."""
    sub = visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    _may_use(session, sub, viewer)
    if sub.channel != Channel.WEBHOOK:
        raise ConflictError("a notification channel has no signing secret")
    secret = rotate_secret(session, pepper, sub, overlap_s=overlap_s)
    session.commit()
    return NewSecret(sub, secret)


def queue_test(session: Session, *, subscription_id: int, viewer: Principal, limits: LimitSettings) -> int:
    """:func:`send_test` to a subscription ``viewer`` may manage (paused or not); :class:`ConflictError`
    when it is disabled, :class:`ThrottledError` beyond the test messages ``limits`` allow the viewer and
    the patient. Returns the delivery id."""
    sub = visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    _may_use(session, sub, viewer)
    if sub.disabled_at is not None:
        raise ConflictError(f"the endpoint is disabled: {sub.disabled_reason}")
    if sub.channel == Channel.EMAIL and sub.confirmed_at is None:
        raise ConflictError(f"{sub.email} is not confirmed yet: its owner follows the link in the confirmation e-mail")
    rules = limits_service.rules_for(limits, LimitKind.WEBHOOK_TEST, user_id=viewer.id, patient_id=sub.patient_id)
    limits_service.take(session, rules=rules, now=utcnow())
    delivery_id = send_test(session, subscription_id)
    session.commit()
    return delivery_id


@dataclass(frozen=True)
class LinkResult:
    """What following the link of an e-mail did (or would do), to which address and patient (for the page)."""

    outcome: LinkOutcome
    address: str | None = None
    patient_name: str | None = None


UNSUBSCRIBED = "unsubscribed: the recipient used the link in an e-mail"


def follow_link(session: Session, *, pepper: bytes, purpose: TokenPurpose, token: str, act: bool) -> LinkResult:
    """Follow the link of an e-mail, no login needed (the signed token is the recipient's proof), or with
    ``act`` false only say what it would do (opening a link changes nothing: mail scanners open them all).

    A confirmation link confirms the address of its subscription, and alerts go to it from then on (not
    once it has expired, or a newer confirmation e-mail was sent).  An unsubscribe link disables the
    subscription and drops its messages not sent yet; sending to the address again needs a new confirmation.
    """
    token = token.strip()
    sub = _from_link(session, pepper, token, purpose)
    if sub is None:
        return LinkResult(LinkOutcome.INVALID)
    found = LinkResult(LinkOutcome.DONE, sub.email, message.patient_facts(session, sub.patient_id).name)
    now = utcnow()
    if purpose == TokenPurpose.CONFIRM:
        parsed = tokens.parse(token)
        if sub.confirmed_at is not None:
            return replace(found, outcome=LinkOutcome.ALREADY)
        if parsed is None or parsed.expires_at is None or parsed.expires_at <= now:
            return replace(found, outcome=LinkOutcome.EXPIRED)
        if act:
            sub.confirmed_at = now
    else:
        if sub.disabled_at is not None and sub.disabled_reason == UNSUBSCRIBED:
            return replace(found, outcome=LinkOutcome.ALREADY)
        if act:
            sub.disabled_at, sub.disabled_reason = now, UNSUBSCRIBED
            sub.confirmed_at = sub.confirmation_sent_at = None
            webhooks_repo.cancel_in_flight(session, sub.id, now)
    if act:
        session.commit()
    return found


RESEND_AFTER_S = 60.0
"""A new confirmation e-mail at most once a minute: the form must not become a way to flood an inbox."""


def resend_confirmation(
    session: Session, *, pepper: bytes, settings: WebhookSettings, subscription_id: int, viewer: Principal
) -> int:
    """:func:`request_confirmation` again for an e-mail subscription ``viewer`` may manage that is not
    confirmed; returns the delivery id."""
    sub = visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    _may_use(session, sub, viewer)
    if sub.channel != Channel.EMAIL:
        raise ConflictError("only an e-mail subscription is confirmed")
    if sub.confirmed_at is not None:
        raise ConflictError(f"{sub.email} is confirmed already")
    if sub.disabled_at is not None:
        raise ConflictError("it is switched off: re-enable it, which sends a new confirmation e-mail")
    _mail_relay_set(settings)
    now = utcnow()
    if sub.confirmation_sent_at is not None:
        wait_s = RESEND_AFTER_S - (now - sub.confirmation_sent_at).total_seconds()
        if wait_s > 0:
            raise ThrottledError(
                f"a confirmation e-mail was sent a moment ago; you can send another in {wait_s:.0f} s",
                retry_after_s=max(1, round(wait_s)),
            )
    delivery_id = request_confirmation(session, pepper=pepper, settings=settings, sub=sub, now=now)
    session.commit()
    return delivery_id


def delivery_log(session: Session, *, subscription_id: int, viewer: Principal, limit: int) -> list[DeliveryLog]:
    """The newest ``limit`` (1 … 1000) deliveries of a subscription ``viewer`` may see, with their attempts."""
    sub = visible_subscription(session, subscription_id=subscription_id, viewer=viewer)
    limit = max(1, min(limit, MAX_DELIVERIES))
    return [
        DeliveryLog(
            delivery,
            [visibility.attempt_seen_by(viewer, AttemptOut.model_validate(a), url=sub.url) for a in attempts],
        )
        for delivery, attempts in webhooks_repo.recent_deliveries(session, subscription_id, limit)
    ]
