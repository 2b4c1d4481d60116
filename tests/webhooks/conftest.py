"""Fixtures of the channel tests: a real SMTP server on loopback (aiosmtpd) that keeps what it receives."""

from __future__ import annotations

import email
import email.policy
from dataclasses import dataclass, field
from email.message import EmailMessage

import pytest
from aiosmtpd.controller import Controller
from aiosmtpd.smtp import AuthResult, LoginPassword

from carewatch.bench.net import free_port

SMTP_USER, SMTP_PASSWORD = "carewatch", "smtp-pass-7Qx9"


@dataclass
class SmtpSink:
    """An SMTP server on ``127.0.0.1:port`` that wants ``SMTP_USER``/``SMTP_PASSWORD`` and keeps each mail."""

    port: int
    inbox: list[EmailMessage] = field(default_factory=list)

    def url(self, to: str = "daughter@example.org") -> str:
        """The Apprise URL of an e-mail channel to this server: plain SMTP (``mailto://``) on its port."""
        return f"mailto://{SMTP_USER}:{SMTP_PASSWORD}@127.0.0.1:{self.port}?to={to}&from=carewatch@example.org"

    async def handle_DATA(self, server, session, envelope) -> str:
        self.inbox.append(email.message_from_bytes(envelope.content, policy=email.policy.default))
        return "250 OK"


def _login(server, session, envelope, mechanism, auth_data) -> AuthResult:
    ok = isinstance(auth_data, LoginPassword) and (auth_data.login, auth_data.password) == (
        SMTP_USER.encode(),
        SMTP_PASSWORD.encode(),
    )
    return AuthResult(success=ok)


@pytest.fixture
def smtp_sink():
    sink = SmtpSink(free_port())
    # no TLS on loopback: the login goes in the clear, which is what mailto:// (not mailtos://) asks for
    controller = Controller(sink, hostname="127.0.0.1", port=sink.port, authenticator=_login, auth_require_tls=False)
    controller.start()
    yield sink
    controller.stop()
