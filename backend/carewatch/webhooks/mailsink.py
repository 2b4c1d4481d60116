"""A local SMTP server that prints every mail it receives: the demo's mail relay and its relative's inbox,
so a new user reads exactly what a relative would (e-mails go through the worker like any other message)."""

from __future__ import annotations

import email
import email.policy
import sys
from typing import Any, TextIO

from aiosmtpd.controller import Controller


class _Printer:
    def __init__(self, out: TextIO) -> None:
        self.out = out

    async def handle_DATA(self, server: Any, session: Any, envelope: Any) -> str:
        mail = email.message_from_bytes(envelope.content, policy=email.policy.default)
        body = mail.get_body(preferencelist=("plain",))
        text = body.get_content().strip() if body is not None else ""
        thread = f" (in reply to {mail['In-Reply-To']})" if mail["In-Reply-To"] else ""
        print(f"\n[e-mail to {mail['To']}] {mail['Subject']}{thread}\n{text}\n", file=self.out, flush=True)
        return "250 OK"


class MailSink:
    """``start()`` an SMTP server on ``host:port`` (no TLS, no login: loopback only) that prints each mail."""

    def __init__(self, *, host: str = "127.0.0.1", port: int, out: TextIO = sys.stdout) -> None:
        self.host, self.port = host, port
        self._controller = Controller(_Printer(out), hostname=host, port=port)

    def start(self) -> MailSink:
        self._controller.start()
        return self

    def stop(self) -> None:
        self._controller.stop()
