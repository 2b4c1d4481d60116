"""A tiny webhook receiver: verifies Standard Webhooks signatures and prints deliveries.

Used by ``carewatch webhook-listen``, the demo and the tests (without a
secret it keeps any JSON POST: an ntfy-style endpoint too).  Answers 204
to a verified delivery, 400 to a bad signature; ``fail_first`` answers 503
to the first N requests (to watch the retries).  A request whose body ends
before its ``content-length`` (the sender died mid-request) is not a
delivery: it is counted in ``incomplete`` and not answered.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from standardwebhooks import Webhook, WebhookVerificationError


class Receiver:
    """A real HTTP server on ``host:port`` (0 picks a free port) in a background thread.

    ``received`` holds ``{"id", "timestamp", "signature", "headers", "body", "verified", "payload", "at"}`` per
    request, ``at`` being ``time.time()`` on arrival.
    """

    def __init__(
        self,
        secret: str | None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        fail_first: int = 0,
        status: int = 204,
        on_delivery: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.secret = secret
        self.fail_first = fail_first
        self.status = status
        self.on_delivery = on_delivery
        self.received: list[dict[str, Any]] = []
        self.incomplete = 0
        self.lock = threading.Lock()
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                try:
                    expected = int(self.headers.get("content-length", 0))
                except ValueError:
                    expected = -1
                if expected < 0:
                    self.send_error(400, "bad content-length")
                    return
                try:
                    body = self.rfile.read(expected)
                except OSError:  # reset mid-body
                    body = b""
                if len(body) < expected:
                    with receiver.lock:
                        receiver.incomplete += 1
                    self.close_connection = True
                    return
                receiver._handle(self, body)

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.url = f"http://{host}:{self.server.server_address[1]}/hook"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def _handle(self, handler: BaseHTTPRequestHandler, body: bytes) -> None:
        headers = {k.lower(): v for k, v in handler.headers.items()}
        record = {
            "id": headers.get("webhook-id"),
            "timestamp": headers.get("webhook-timestamp"),
            "signature": headers.get("webhook-signature"),
            "headers": headers,
            "body": body,
            "at": time.time(),
            "verified": False,
            "payload": None,
        }
        with self.lock:
            self.received.append(record)
            failing = len(self.received) <= self.fail_first
        if failing:
            return self._answer(handler, 503, b"not yet")
        try:
            record["payload"] = Webhook(self.secret).verify(body, headers) if self.secret else json.loads(body)
            record["verified"] = bool(self.secret)
        except (WebhookVerificationError, ValueError) as exc:
            return self._answer(handler, 400, f"bad signature: {exc}".encode())
        if self.on_delivery:
            self.on_delivery(record)
        self._answer(handler, self.status, b"")

    @staticmethod
    def _answer(handler: BaseHTTPRequestHandler, status: int, body: bytes) -> None:
        handler.send_response(status)
        handler.send_header("content-length", str(len(body)))
        handler.end_headers()
        handler.wfile.write(body)

    def start(self) -> Receiver:
        self.thread.start()
        return self

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()

    def verified(self) -> list[dict[str, Any]]:
        with self.lock:
            return [r for r in self.received if r["verified"]]
