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
"""

from __future__ import annotations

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

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = HEADERS + ((HSTS,) if scope.get("scheme") == "https" else ())

        async def with_headers(message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers.extend((name, value) for name, value in extra if name not in present)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)
