"""A short-lived response cache for the dashboard's polling GETs (micro-caching).

Many screens poll the same patient list and speed histories every few
seconds; answers younger than ``ttl_s`` (``CAREWATCH_API_CACHE_TTL_S``,
default 1 s, 0 turns it off) are served again without touching the
database.  Entries are keyed by the caller's credential (bearer token or
session cookie) plus method, path, query and ``Accept``, so nobody is ever
served another user's answer; only 200 answers of ``GET /api/v1/patients…``
are kept.  Any state-changing request handled by this process empties the
cache (logout, password change, acknowledgements are visible at once here).

An answer older than ``ttl_s`` but younger than ``STALE_FACTOR × ttl_s``
is served while one background request refreshes it (RFC 5861
stale-while-revalidate); a refresh that does not answer 200 (the session
ended) drops the entry.  Concurrent misses of one key wait for one
computation.  So another worker process may serve an answer up to
``STALE_FACTOR × ttl_s`` old.
"""

from __future__ import annotations

import asyncio
import threading
import logging
import time
from collections import OrderedDict

logger = logging.getLogger(__name__)
PREFIX = "/api/v1/patients"
MAX_ENTRIES = 4096
MAX_BODY = 4 * 1024 * 1024
STALE_FACTOR = 3.0


def ttl_from_env() -> float:
    from carewatch.api.settings import ApiSettings

    return ApiSettings().cache_ttl_s


class ResponseCache:
    def __init__(self, app, ttl_s: float | None = None) -> None:
        self.app = app
        self.ttl_s = ttl_from_env() if ttl_s is None else ttl_s
        self.items: OrderedDict = OrderedDict()
        self.inflight: dict = {}
        self.tasks: set = set()
        self.lock = threading.Lock()

    def clear(self) -> None:
        with self.lock:
            self.items.clear()

    @staticmethod
    def _key(scope) -> tuple | None:
        headers = dict(scope["headers"])
        credential = headers.get(b"authorization") or headers.get(b"cookie")
        if not credential:
            return None
        return (credential, scope["path"], scope.get("query_string", b""), headers.get(b"accept", b""))

    async def _compute(self, scope, key, receive, send) -> None:
        """Run the app; keep a 200 answer; pass the answer on to ``send`` (None: background refresh)."""
        captured: dict = {"status": None, "headers": None, "body": []}

        async def _send(message):
            if message["type"] == "http.response.start":
                captured["status"], captured["headers"] = message["status"], list(message.get("headers", []))
            elif message["type"] == "http.response.body":
                captured["body"].append(message.get("body", b""))
            if send is not None:
                await send(message)

        async def _empty():
            return {"type": "http.request", "body": b"", "more_body": False}

        try:
            await self.app(scope, receive if send is not None else _empty, _send)
        finally:
            body = b"".join(captured["body"])
            with self.lock:
                self.inflight.pop(key, None)
                if captured["status"] == 200 and len(body) <= MAX_BODY:
                    self.items[key] = (time.monotonic(), captured["headers"], body)
                    self.items.move_to_end(key)
                    while len(self.items) > MAX_ENTRIES:
                        self.items.popitem(last=False)
                else:
                    self.items.pop(key, None)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or self.ttl_s <= 0:
            return await self.app(scope, receive, send)
        if scope["method"] != "GET":
            self.clear()
            return await self.app(scope, receive, send)
        if not scope["path"].startswith(PREFIX):
            return await self.app(scope, receive, send)
        key = self._key(scope)
        if key is None:
            return await self.app(scope, receive, send)
        now = time.monotonic()
        with self.lock:
            hit = self.items.get(key)
            running = self.inflight.get(key)
            age = None if hit is None else now - hit[0]
            refresh = hit is not None and age > self.ttl_s and running is None and age <= STALE_FACTOR * self.ttl_s
            if refresh:
                self.inflight[key] = running = asyncio.get_running_loop().create_future()
        if hit is not None and age <= STALE_FACTOR * self.ttl_s:
            if refresh:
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

    async def _refresh(self, scope, key, running) -> None:
        try:
            await self._compute(scope, key, None, None)
        except Exception:  # a background refresh has no caller: the stale answer stays, the next request retries
            logger.warning("background refresh of %s failed", scope.get("path"), exc_info=True)
        finally:
            if not running.done():
                running.set_result(None)

    @staticmethod
    async def _replay(hit, send) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": hit[1]})
        await send({"type": "http.response.body", "body": hit[2]})
