"""HTTP hardening headers on every response (OWASP ASVS 14.4).

* ``Content-Security-Policy``: scripts only from this origin (the dashboard
  loads ES modules and the local plotly.js bundle; no inline script); styles
  may be inline (plotly.js and the dashboard set element styles); nothing may
  frame the dashboard (clickjacking);
* ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: no-referrer`` (alert
  links carry patient ids), ``Permissions-Policy`` denying sensors and camera;
* ``Strict-Transport-Security`` when the request came over HTTPS (directly or,
  with uvicorn's proxy headers, through a trusted proxy).

The ``server`` banner is switched off where uvicorn is started (``carewatch serve``).

Beside them, two guards that answer before any route runs:

* :class:`BodyLimit`: every request body is bounded (413 from the declared
  ``Content-Length`` before a byte is read, or as soon as a streamed body
  passes the limit): small for the JSON routes, the ingest limit only on
  ``/api/v1/ingest``, whose route checks the key before reading the body;
* :class:`AllowedMethods`: a path the API serves with a method it does not
  gets 405 with the ``Allow`` header of *all* the path's routes; ``HEAD`` is
  answered wherever ``GET`` is (the same headers, no body), ``OPTIONS`` with
  204 and ``Allow``.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from starlette.exceptions import HTTPException
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from carewatch.api.problems import problem

CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "font-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'self'; form-action 'self'; "
    "frame-ancestors 'none'"
)
HEADERS = (
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), accelerometer=(), gyroscope=()"),
)
HSTS = (b"strict-transport-security", b"max-age=31536000; includeSubDomains")


class SecurityHeaders:
    """Pure ASGI middleware: adds :data:`HEADERS` (and HSTS over HTTPS) unless a response set them itself."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = HEADERS + ((HSTS,) if scope.get("scheme") == "https" else ())

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers.extend((name, value) for name, value in extra if name not in present)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when a streamed body passes the limit (FastAPI re-raises HTTP exceptions)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body larger than {limit} bytes")


class BodyLimit:
    """Pure ASGI middleware bounding request bodies: ``limit_bytes`` everywhere, ``limits_by_path`` overrides."""

    def __init__(self, app: ASGIApp, *, limit_bytes: int, limits_by_path: dict[str, int] | None = None) -> None:
        self.app = app
        self.limit_bytes = limit_bytes
        self.limits_by_path = limits_by_path or {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.limits_by_path.get(scope["path"], self.limit_bytes)
        declared = dict(scope["headers"]).get(b"content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > limit):
            status, detail = (
                (413, f"request body larger than {limit} bytes")
                if declared.isdigit()
                else (400, "Content-Length is not a number")
            )
            await problem(status, detail, instance=scope["path"], headers={"connection": "close"})(scope, receive, send)
            return
        received = 0

        async def bounded() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        await self.app(scope, bounded, send)


class AllowedMethods:
    """Pure ASGI middleware: 405 with the full ``Allow`` list, ``HEAD`` for ``GET``, ``OPTIONS``.

    ``routes`` returns ``(path template, methods)`` pairs; it is read on
    the first request (the routers are all included by then).
    """

    def __init__(self, app: ASGIApp, *, routes: Callable[[], list[tuple[str, set[str]]]]) -> None:
        self.app = app
        self.routes = routes
        self._table: list[tuple[re.Pattern[str], frozenset[str]]] | None = None

    def allowed(self, path: str) -> set[str] | None:
        """Methods the API serves ``path`` with (``HEAD`` and ``OPTIONS`` included); None if it serves none."""
        if self._table is None:
            self._table = [(compile_path(template)[0], frozenset(m)) for template, m in self.routes()]
        methods: set[str] = set()
        for pattern, route_methods in self._table:
            if pattern.match(path):
                methods |= route_methods
        if not methods:
            return None
        return methods | ({"HEAD"} if "GET" in methods else set()) | {"OPTIONS"}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        allowed = self.allowed(scope["path"])
        method = scope["method"]
        if allowed is None or (method in allowed and method not in ("HEAD", "OPTIONS")):
            await self.app(scope, receive, send)
            return
        allow = (b"allow", ", ".join(sorted(allowed)).encode())
        if method == "OPTIONS":
            await send({"type": "http.response.start", "status": 204, "headers": [allow]})
            await send({"type": "http.response.body", "body": b""})
        elif method == "HEAD":
            await self.app({**scope, "method": "GET"}, receive, _without_body(send))
        else:
            await problem(
                405, f"{method} is not allowed here", instance=scope["path"], headers={"allow": allow[1].decode()}
            )(scope, receive, send)


def _without_body(send: Send) -> Send:
    async def head_send(message: Message) -> None:
        if message["type"] == "http.response.body":
            message = {**message, "body": b""}
        await send(message)

    return head_send
