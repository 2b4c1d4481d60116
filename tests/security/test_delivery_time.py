"""Delivery time (issue 24), against a real uvicorn, a real receiver and the real dispatcher: a name that
passes the target check and then resolves to loopback (DNS rebinding) reaches nothing, redirects are never
followed, and what a relative reads of a failed attempt names no internal address.

The rebinding name answers like an attacker's DNS server with a TTL of 0 would at the worst moment: a
public address to the target check (``targets.check_host``, at subscription and before each attempt), the
loopback address of the receiver to every other lookup — the one a connection makes.  The name is faked at
the lowest level, ``_socket.getaddrinfo``, so every resolver above it (the check, httpx, requests inside
Apprise, smtplib) sees the same answers.
"""

from __future__ import annotations

import _socket
import socket
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from aiosmtpd.controller import Controller
from aiosmtpd.smtp import AuthResult

from carewatch.bench.net import free_port
from carewatch.webhooks.delivery import Dispatcher
from carewatch.webhooks.listen import Receiver
from carewatch.webhooks.settings import WebhookSettings

PEPPER = b"test-pepper"
REBIND = "rebind.example"
PUBLIC = "93.184.216.34"


def _in_the_check() -> bool:
    frame = sys._getframe(2)
    while frame is not None:
        if frame.f_code.co_name == "check_host" and frame.f_globals.get("__name__") == "carewatch.webhooks.targets":
            return True
        frame = frame.f_back
    return False


@pytest.fixture
def rebinding(monkeypatch):
    """``rebind.example``: public to the target check, 127.0.0.1 to every other lookup; ``lookups`` counts
    the answers of each kind."""
    real = _socket.getaddrinfo
    lookups = {"public": 0, "loopback": 0}

    def getaddrinfo(host, port, family=0, type=0, proto=0, flags=0):
        name = host.decode() if isinstance(host, bytes) else host
        if name != REBIND:
            return real(host, port, family, type, proto, flags)
        kind = "public" if _in_the_check() else "loopback"
        lookups[kind] += 1
        address = PUBLIC if kind == "public" else "127.0.0.1"
        return [(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP, "", (address, int(port or 0)))]

    monkeypatch.setattr(_socket, "getaddrinfo", getaddrinfo)
    return lookups


@pytest.fixture
def receiver():
    r = Receiver(None, status=200).start()
    yield r
    r.stop()


def _port(url: str) -> int:
    return int(url.split(":")[2].split("/")[0])


def _send(site, settings: WebhookSettings) -> int:
    dispatcher = Dispatcher(site.db, PEPPER, settings, "test")
    try:
        return dispatcher.run_once()
    finally:
        dispatcher.close()


def _subscribe_and_test(site, url: str, who: str = "rel1") -> int:
    r = site.http.post(f"/api/v1/patients/{site.p1}/webhooks", headers=site.h[who], json={"url": url})
    assert r.status_code == 201, r.text
    sub_id = r.json()["id"]
    assert site.http.post(f"/api/v1/webhooks/{sub_id}/test", headers=site.h[who]).status_code == 202
    return sub_id


def _attempts(site, sub_id: int, who: str) -> list[dict]:
    r = site.http.get(f"/api/v1/webhooks/{sub_id}/deliveries", headers=site.h[who])
    assert r.status_code == 200, r.text
    return [a for d in r.json() for a in d["log"]]


STRICT = WebhookSettings(allow_private_targets=False, retry_schedule_s=(0.0, 3600.0), timeout_s=10.0)


def test_a_webhook_whose_name_rebinds_to_loopback_reaches_nothing(site, rebinding, receiver):
    sub_id = _subscribe_and_test(site, f"http://{REBIND}:{_port(receiver.url)}/hook")
    assert _send(site, STRICT) == 1
    assert receiver.received == []  # before the fix: the test message, on loopback
    assert rebinding["loopback"] >= 1  # the connection did look the name up again
    (attempt,) = _attempts(site, sub_id, "rel1")
    assert attempt["error"] == f"refused target: {REBIND} is not a public internet address"
    assert "127.0.0.1" not in str(attempt) and PUBLIC not in str(attempt)


def test_an_ntfy_channel_whose_server_rebinds_reaches_nothing(site, rebinding, receiver):
    sub_id = _subscribe_and_test(site, f"ntfy://{REBIND}:{_port(receiver.url)}/ada")
    assert _send(site, STRICT) == 1
    assert receiver.received == []
    (attempt,) = _attempts(site, sub_id, "rel1")
    assert attempt["error"] == f"refused target: {REBIND} is not a public internet address"
    assert "127.0.0.1" not in str(attempt)


class _Inbox:
    def __init__(self) -> None:
        self.mails: list[bytes] = []

    async def handle_DATA(self, server, session, envelope) -> str:
        self.mails.append(envelope.content)
        return "250 OK"


@pytest.fixture
def smtp_server():
    inbox, port = _Inbox(), free_port()
    controller = Controller(
        inbox,
        hostname="127.0.0.1",
        port=port,
        authenticator=lambda *args: AuthResult(success=True),
        auth_require_tls=False,
    )
    controller.start()
    yield inbox, port
    controller.stop()


def test_an_email_channel_whose_smtp_server_rebinds_reaches_nothing(site, rebinding, smtp_server):
    inbox, port = smtp_server
    url = f"mailto://user:pass@{REBIND}:{port}?to=daughter@example.org&from=carewatch@example.org"
    sub_id = _subscribe_and_test(site, url)
    assert _send(site, STRICT) == 1
    assert inbox.mails == []
    (attempt,) = _attempts(site, sub_id, "rel1")
    assert attempt["error"] == f"refused target: {REBIND} is not a public internet address"


class _Redirect(BaseHTTPRequestHandler):
    """Answers every POST with a 307 to ``location``, naming it in the body as well."""

    location = ""

    def do_POST(self) -> None:
        self.rfile.read(int(self.headers.get("content-length", 0)))
        body = f"moved to {self.location}".encode()
        self.send_response(307)
        self.send_header("location", self.location)
        self.send_header("content-length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def redirect_to(receiver):
    """A server on loopback whose every answer redirects to ``receiver`` (another port on 127.0.0.1)."""
    handler = type("Handler", (_Redirect,), {"location": receiver.url})
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


@pytest.fixture
def loopback_allowed(monkeypatch):
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")


LOOPBACK = WebhookSettings(allow_private_targets=True, retry_schedule_s=(0.0, 3600.0), timeout_s=10.0)


@pytest.mark.parametrize("scheme", ["http", "ntfy"])
def test_redirects_are_never_followed(loopback_allowed, site, redirect_to, receiver, scheme):
    """Not even to loopback with private targets allowed: a redirect is an answer, never a second request."""
    path = "hook" if scheme == "http" else "ada"
    sub_id = _subscribe_and_test(site, f"{scheme}://localhost:{redirect_to}/{path}")
    assert _send(site, LOOPBACK) == 1
    assert receiver.received == []
    (attempt,) = _attempts(site, sub_id, "admin")
    if scheme == "http":
        assert attempt["status_code"] == 307 and "moved to" in attempt["response_head"]
    (seen,) = _attempts(site, sub_id, "rel1")
    assert seen["response_head"] is None and "127.0.0.1" not in (seen["error"] or ""), seen


def test_a_failed_attempt_names_no_internal_address_to_a_relative(site, rebinding, monkeypatch):
    """Whatever a library puts in its message, the relative reads the attempt without addresses they did not
    give; an admin reads it whole."""
    from carewatch.webhooks import delivery

    def leaky(self, target, message_id, body, started):
        raise RuntimeError("connect to 10.20.30.40:8443 via [fd00::17]:3128 failed")

    monkeypatch.setattr(delivery.Dispatcher, "_post", leaky)
    sub_id = _subscribe_and_test(site, f"http://{REBIND}:8443/hook")
    assert _send(site, STRICT) == 1
    (seen,) = _attempts(site, sub_id, "rel1")
    assert "10.20.30.40" not in seen["error"] and "fd00::17" not in seen["error"], seen
    assert "RuntimeError" in seen["error"]
    (whole,) = _attempts(site, sub_id, "admin")
    assert "10.20.30.40" in whole["error"]


@pytest.mark.parametrize(
    ("error", "seen"),
    [
        ("connect to 10.20.30.40:8443 failed", "connect to [address]:8443 failed"),
        ("via [fd00::17]:3128 and fe80::1%eth0", "via [[address]]:3128 and [address]"),
        ("HTTPConnectionPool(host='93.184.216.34', port=80)", "HTTPConnectionPool(host='93.184.216.34', port=80)"),
        ("timed out at 06:59:21.685471, version 1.2.3.4.5", "timed out at 06:59:21.685471, version 1.2.3.4.5"),
    ],
)
def test_the_addresses_a_relative_did_not_give_are_hidden(error, seen):
    from carewatch.webhooks.visibility import without_addresses

    assert without_addresses(error, url="http://93.184.216.34/hook") == seen
