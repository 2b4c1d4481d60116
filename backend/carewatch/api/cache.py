"""A short-lived cache of the dashboard's polling GETs (micro-caching), shared by
everyone who may see the same answer.

Every screen polls the patient list and a few result series every few
seconds.  Answers younger than ``ttl_s`` (``CAREWATCH_API_CACHE_TTL_S``,
default 1 s, 0 turns it off) are served again without running the endpoint.

* **Who shares an answer.**  The credential (bearer token or session cookie)
  is resolved to its account first — from a principal cache no older than
  ``ttl_s`` and never past the session's expiry, otherwise with one indexed
  query — and answers are keyed by the *audience*: the role for staff (every
  nurse sees the same patient list; admins have their own entries) and the
  user for a relative (who sees only their linked patients).  An unknown,
  expired or revoked credential is never served from the cache: the request
  goes to the endpoint, which answers 401.  So 50 nurses polling with 50
  sessions cost one computation per ``ttl_s`` per worker process.
* **What is cached.**  Only ``GET`` answers with status 200 of the polling
  endpoints in ``CACHED`` (the list, one patient, speed, bouts, events, daily
  summaries), whose bodies depend on nothing but the audience and the URL.
* **Freshness.**  A successful (2xx/3xx) state-changing request with a
  credential handled by this process (except frame ingest, which only moves
  the data on) empties both caches, so an acknowledgement, a logout or a new
  link is visible at once here — an anonymous, refused or failed request
  (or an ``OPTIONS``) leaves them alone, so nobody can empty them at will; another
  worker process serves answers at most ``STALE_FACTOR × ttl_s`` old and
  honours a logout within ``ttl_s``.  An answer older than ``ttl_s`` is
  served while one background request refreshes it (RFC 5861
  stale-while-revalidate); concurrent misses of one key wait for one
  computation.
"""

from __future__ import annotations

import asyncio
import logging
import re
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from http.cookies import SimpleCookie

import anyio
from sqlalchemy.exc import DBAPIError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts.enums import STAFF
from carewatch.store.db import Database

logger = logging.getLogger(__name__)
CACHED = re.compile(r"^/api/v1/patients(/\d+(/(speed|bouts|events|daily))?)?/?$")
NO_INVALIDATION = ("/api/v1/ingest",)
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
MAX_ENTRIES = 4096
MAX_PRINCIPALS = 16384
MAX_BODY = 4 * 1024 * 1024
clock = time.monotonic
"""Seconds for the ages of entries (a module attribute so that tests can move time themselves)."""
STALE_FACTOR = 3.0
COOKIE = b"carewatch_session"

CacheKey = tuple[str, str, bytes, bytes]  # audience, path, query string, Accept header


@dataclass(frozen=True, slots=True)
class _Entry:
    """A kept 200 answer: when it was computed, its headers and its body."""

    at: float
    headers: list[tuple[bytes, bytes]]
    body: bytes


@dataclass(slots=True)
class _Captured:
    """An answer as the app sends it."""

    status: int | None = None
    headers: list[tuple[bytes, bytes]] = field(default_factory=list)
    body: list[bytes] = field(default_factory=list)


def credential_of(headers: dict[bytes, bytes]) -> str | None:
    """The bearer token or the session cookie of a request, as sent."""
    auth = headers.get(b"authorization", b"")
    if auth[:7].lower() == b"bearer ":
        return auth[7:].strip().decode("latin-1") or None
    raw = headers.get(b"cookie")
    if raw and COOKIE in raw:
        jar = SimpleCookie()
        try:
            jar.load(raw.decode("latin-1"))
        except Exception:  # a malformed Cookie header: not cacheable, the endpoint answers
            return None
        morsel = jar.get(COOKIE.decode())
        return morsel.value if morsel is not None else None
    return None


class Principals:
    """Credential → audience (``role:nurse``, ``user:17``), each entry at most ``ttl_s`` old."""

    def __init__(self, ttl_s: float) -> None:
        self.ttl_s = ttl_s
        self.items: OrderedDict[str, tuple[float, str]] = OrderedDict()
        self.lock = threading.Lock()

    def clear(self) -> None:
        with self.lock:
            self.items.clear()

    def cached(self, credential: str) -> str | None:
        now = clock()
        with self.lock:
            hit = self.items.get(credential)
            if hit is None:
                return None
            if hit[0] < now:
                del self.items[credential]
                return None
            return hit[1]

    def resolve(self, db: Database, credential: str) -> str | None:
        """Look the credential up in the database (blocking); None if it is not a live session."""
        from carewatch.accounts.service import token_hash
        from carewatch.store.models import utcnow

        now = utcnow()
        with db.session() as s:
            found = accounts_repo.live_session(s, token_hash(credential), now)
        if found is None:
            return None
        audience = f"role:{found.role}" if found.role in STAFF else f"user:{found.user_id}"
        until = clock() + min(self.ttl_s, (found.expires_at - now).total_seconds())
        with self.lock:
            self.items[credential] = (until, audience)
            self.items.move_to_end(credential)
            while len(self.items) > MAX_PRINCIPALS:
                self.items.popitem(last=False)
        return audience


class ResponseCache:
    def __init__(self, app: ASGIApp, *, ttl_s: float) -> None:
        self.app = app
        self.ttl_s = ttl_s
        self.principals = Principals(self.ttl_s)
        self.items: OrderedDict[CacheKey, _Entry] = OrderedDict()
        self.inflight: dict[CacheKey, asyncio.Future[None]] = {}
        self.tasks: set[asyncio.Task[None]] = set()
        self.lock = threading.Lock()

    def clear(self) -> None:
        self.principals.clear()
        with self.lock:
            self.items.clear()

    async def _audience(self, scope: Scope) -> str | None:
        credential = credential_of(dict(scope["headers"]))
        if credential is None:
            return None
        audience = self.principals.cached(credential)
        if audience is None:
            db: Database | None = getattr(scope["app"].state, "db", None)
            if db is None:
                return None
            try:
                audience = await anyio.to_thread.run_sync(self.principals.resolve, db, credential)
            except (DBAPIError, PoolTimeout):  # the database is away: not cached; the endpoint answers (503)
                return None
        return audience

    async def _compute(self, scope: Scope, key: CacheKey, receive: Receive | None, send: Send | None) -> None:
        """Run the app; keep a 200 answer; pass the answer on to ``send`` (None, with ``receive``: background
        refresh)."""
        captured = _Captured()

        async def _send(message: Message) -> None:
            if message["type"] == "http.response.start":
                captured.status, captured.headers = message["status"], list(message.get("headers", []))
            elif message["type"] == "http.response.body":
                captured.body.append(message.get("body", b""))
            if send is not None:
                await send(message)

        async def _empty() -> Message:
            return {"type": "http.request", "body": b"", "more_body": False}

        try:
            await self.app(scope, receive if receive is not None else _empty, _send)
        finally:
            body = b"".join(captured.body)
            with self.lock:
                self.inflight.pop(key, None)
                if captured.status == 200 and len(body) <= MAX_BODY:
                    self.items[key] = _Entry(clock(), captured.headers, body)
                    self.items.move_to_end(key)
                    while len(self.items) > MAX_ENTRIES:
                        self.items.popitem(last=False)
                else:
                    self.items.pop(key, None)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or self.ttl_s <= 0:
            return await self.app(scope, receive, send)
        if scope["method"] != "GET":
            if (
                scope["method"] in STATE_CHANGING
                and not scope["path"].startswith(NO_INVALIDATION)
                and credential_of(dict(scope["headers"])) is not None
            ):
                return await self.app(scope, receive, self._clearing_on_success(send))
            return await self.app(scope, receive, send)
        if not CACHED.match(scope["path"]):
            return await self.app(scope, receive, send)
        audience = await self._audience(scope)
        if audience is None:
            return await self.app(scope, receive, send)
        headers = dict(scope["headers"])
        key: CacheKey = (audience, scope["path"], scope.get("query_string", b""), headers.get(b"accept", b""))
        now = clock()
        with self.lock:
            hit = self.items.get(key)
            running = self.inflight.get(key)
            age = None if hit is None else now - hit.at
            refresh = age is not None and age > self.ttl_s and running is None and age <= STALE_FACTOR * self.ttl_s
            if refresh:
                self.inflight[key] = running = asyncio.get_running_loop().create_future()
        if hit is not None and age is not None and age <= STALE_FACTOR * self.ttl_s:
            if refresh and running is not None:
                task = asyncio.create_task(self._refresh(dict(scope), key, running))
                self.tasks.add(task)
                task.add_done_callback(self.tasks.discard)
            return await self._replay(hit, send)
        if running is not None:  # another request computes this answer right now
            await asyncio.shield(running)
            with self.lock:
                hit = self.items.get(key)
            if hit is not None:
                return await self._replay(hit, send)
            return await self.app(scope, receive, send)
        with self.lock:
            self.inflight[key] = running = asyncio.get_running_loop().create_future()
        try:
            await self._compute(scope, key, receive, send)
        finally:
            if not running.done():
                running.set_result(None)

    def _clearing_on_success(self, send: Send) -> Send:
        async def clearing_send(message: Message) -> None:
            if message["type"] == "http.response.start" and message["status"] < 400:
                self.clear()  # the change is committed before its answer starts
            await send(message)

        return clearing_send

    async def _refresh(self, scope: Scope, key: CacheKey, running: asyncio.Future[None]) -> None:
        try:
            await self._compute(scope, key, None, None)
        except Exception:  # a background refresh has no caller: the stale answer stays, the next request retries
            logger.warning("background refresh of %s failed", scope.get("path"), exc_info=True)
        finally:
            if not running.done():
                running.set_result(None)

    @staticmethod
    async def _replay(hit: _Entry, send: Send) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": hit.headers})
        await send({"type": "http.response.body", "body": hit.body})
