"""E-mail through the site's one mail relay (``CAREWATCH_MAIL_*``): the confirmation of an address, and
every alert of an e-mail subscription, each with a one-click unsubscribe link (RFC 8058) in its headers and
its text.  The messages of one incident form one thread in the recipient's mail program: the first one's
``Message-ID`` is named by the later ones' ``In-Reply-To`` and ``References``, and their subject is the
first one's with ``Re:``.

The relay is the operator's, set in the settings, so it is not held to the private-target rule of
channels a relative points at; its password is read from the settings (or their file) at each send and
never stored, logged or shown.
"""

from __future__ import annotations

import smtplib
import ssl
from dataclasses import dataclass
from email.headerregistry import Address
from email.message import EmailMessage
from email.utils import formatdate

from carewatch.errors import InputError
from carewatch.webhooks import payload
from carewatch.webhooks.enums import EventType, MailSecurity, Urgency
from carewatch.webhooks.settings import MailSettings

MAX_ADDRESS = 254
DOMAIN = "carewatch.invalid"
"""The right-hand side of the message ids CareWatch makes (a name that is never anyone's host)."""


def checked_address(text: str) -> str:
    """``text`` as one plain e-mail address (``name@example.org``, the domain lower-cased); an
    :class:`InputError` on the field ``email`` saying what is wrong, in plain words."""
    address = text.strip()
    if not address:
        raise InputError("enter the e-mail address to send the alerts to", field="email")
    if len(address) > MAX_ADDRESS or any(c.isspace() or ord(c) < 0x20 for c in address):
        raise InputError("an e-mail address has no spaces and at most 254 characters", field="email")
    local, at, domain = address.rpartition("@")
    if not at or not local or not domain:
        raise InputError("an e-mail address looks like name@example.org", field="email")
    labels = domain.split(".")
    if len(labels) < 2 or not all(labels) or any(label.startswith("-") or label.endswith("-") for label in labels):
        raise InputError(f"{domain!r} is not a mail domain (such as example.org)", field="email")
    try:
        parsed = Address(username=local, domain=domain.lower())
    except (ValueError, IndexError):
        raise InputError("an e-mail address looks like name@example.org", field="email") from None
    return parsed.addr_spec


@dataclass(frozen=True)
class Mail:
    """One e-mail as CareWatch sends it: to one address, plain text, with its unsubscribe link."""

    to: str
    subject: str
    text: str
    message_id: str
    """Without the angle brackets: ``<local>@carewatch.invalid``."""
    unsubscribe_url: str | None = None
    """The one-click unsubscribe URL (None for the confirmation, which subscribes nothing yet)."""
    thread_id: str | None = None
    """The message id of the thread's first message, which this one follows."""
    urgent: bool = False


def message_id(local: str) -> str:
    return f"{local}@{DOMAIN}"


def thread_of(subscription_id: int, incident_id: int) -> str:
    """The message id of the first e-mail of an incident to a subscription: the later ones follow it."""
    return message_id(f"incident-{incident_id}.s{subscription_id}")


def mail_of(body: str, *, to: str, subscription_id: int, delivery_id: str, unsubscribe_url: str | None) -> Mail:
    """The e-mail of a queued body: an incident's first alert starts its thread, the follow-ups and updates
    reply to it (``Re:`` its subject, the news first); a confirmation has no unsubscribe link."""
    notice = payload.notice(body)
    data = payload.data_of(body)
    urgent = notice.urgency == Urgency.URGENT
    if notice.event == EventType.EMAIL_CONFIRMATION:
        return Mail(to, notice.title, notice.text, message_id(delivery_id))
    if notice.event == EventType.TEST:
        return Mail(to, notice.title, notice.text, message_id(delivery_id), unsubscribe_url)
    incident_id = data.get("incident_id") or data["alert_id"]  # (a body queued before incidents: its own)
    thread = thread_of(subscription_id, int(incident_id))
    if notice.event == EventType.ALERT_CREATED and data.get("alert_id") == incident_id:
        return Mail(to, notice.title, notice.text, thread, unsubscribe_url, urgent=urgent)
    return Mail(
        to,
        f"Re: {data.get('incident_title') or notice.title}",
        f"{notice.title}\n\n{notice.text}",
        message_id(delivery_id),
        unsubscribe_url,
        thread_id=thread,
        urgent=urgent,
    )


def build(mail: Mail, settings: MailSettings) -> EmailMessage:
    """The RFC 5322 message of ``mail``, from the relay's sender."""
    msg = EmailMessage()
    msg["From"] = Address(settings.from_name, addr_spec=settings.from_address)
    msg["To"] = mail.to
    msg["Subject"] = mail.subject
    msg["Date"] = formatdate(localtime=False)
    msg["Message-ID"] = f"<{mail.message_id}>"
    msg["Auto-Submitted"] = "auto-generated"  # RFC 3834: no vacation replies to an alarm
    if mail.thread_id is not None:
        msg["In-Reply-To"] = f"<{mail.thread_id}>"
        msg["References"] = f"<{mail.thread_id}>"
    if mail.urgent:
        msg["Importance"] = "high"
        msg["X-Priority"] = "1"
    text = mail.text
    if mail.unsubscribe_url is not None:
        msg["List-Unsubscribe"] = f"<{mail.unsubscribe_url}>"
        msg["List-Unsubscribe-Post"] = "List-Unsubscribe=One-Click"
        text += f"\n\n--\nYou get these e-mails because this address was confirmed for CareWatch alerts.\nStop them: {mail.unsubscribe_url}"
    msg.set_content(text + "\n")
    return msg


def send(mail: Mail, settings: MailSettings) -> str:
    """Send ``mail`` through the relay once; returns a line for the attempt log.  Raises :class:`OSError` (or
    :class:`smtplib.SMTPException`) when it could not be handed over, :class:`InputError` when no relay is
    set."""
    if not settings.host:
        raise InputError("no mail relay is set (CAREWATCH_MAIL_HOST)", field="email")
    message = build(mail, settings)
    host, port, timeout = settings.host, settings.effective_port, settings.timeout_s
    context = ssl.create_default_context()
    smtp: smtplib.SMTP
    if settings.security == MailSecurity.TLS:
        smtp = smtplib.SMTP_SSL(host, port, timeout=timeout, context=context)
    else:
        smtp = smtplib.SMTP(host, port, timeout=timeout)
    with smtp:
        if settings.security == MailSecurity.STARTTLS:
            smtp.starttls(context=context)
        password = settings.secret()
        if settings.username:
            smtp.login(settings.username, password or "")
        smtp.send_message(message)  # one recipient: refused, it raises SMTPRecipientsRefused
    return f"accepted by the mail relay {host}:{port}"
