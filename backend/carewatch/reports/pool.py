"""How many PDF reports one API process prints at once, and who waits.

Chromium takes seconds of CPU per report; on a small machine a few at once would starve the requests of
the staff's dashboards.  :class:`RenderPool` lets ``concurrency`` renders run and up to ``queue`` wait in
line.  A waiting request holds no thread (it awaits a future on the event loop; only a running render
holds a worker thread), so the dashboards' requests keep the thread pool.  One account has at most one
PDF running or waiting: a relative cannot fill the line.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import AsyncIterator
from dataclasses import dataclass

from carewatch.errors import ThrottledError

OWN_RETRY_S = 5
"""Retry-After of a second PDF asked for while the account's first is still printing."""
BUSY_RETRY_S = 10
"""Retry-After when every printer is busy and the line is full."""


class PrinterBusy(Exception):
    """Every printer busy and the line full, or the wait too long: HTTP 503 with ``Retry-After``."""

    def __init__(self, message: str, *, retry_after_s: int) -> None:
        self.detail = message
        self.retry_after_s = retry_after_s
        super().__init__(message)


@dataclass(frozen=True)
class PoolState:
    running: int
    waiting: int
    peak_running: int
    """The most renders that ran at once since the process started."""


class RenderPool:
    """At most ``concurrency`` renders at once and ``queue`` waiting, one per account; used from one event loop."""

    def __init__(self, *, concurrency: int, queue: int) -> None:
        self.concurrency = concurrency
        self.queue = queue
        self._running = 0
        self._peak = 0
        self._waiting: deque[asyncio.Future[None]] = deque()
        self._users: set[int] = set()
        """Accounts with a render reserved: waiting, running, or about to wait."""

    def state(self) -> PoolState:
        return PoolState(self._running, len(self._users) - self._running, self._peak)

    @contextlib.asynccontextmanager
    async def reserve(self, user_id: int) -> AsyncIterator[Ticket]:
        """A place in line for ``user_id``: :class:`ThrottledError` while their last render is running or
        waiting, :class:`PrinterBusy` when every printer is busy and the line is full."""
        if user_id in self._users:
            raise ThrottledError(
                "a PDF report you asked for is still being printed; wait for it", retry_after_s=OWN_RETRY_S
            )
        if self._running >= self.concurrency and self.state().waiting >= self.queue:
            raise PrinterBusy(
                f"the report printer is busy ({self._running} printing, {self.queue} waiting); try again shortly",
                retry_after_s=BUSY_RETRY_S,
            )
        self._users.add(user_id)
        try:
            yield Ticket(self)
        finally:
            self._users.discard(user_id)

    async def _acquire(self, wait_s: float) -> None:
        if self._running < self.concurrency and not any(not w.done() for w in self._waiting):
            self._take()
            return
        waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiting.append(waiter)
        try:
            await asyncio.wait_for(waiter, wait_s)
        except TimeoutError:
            raise PrinterBusy(
                f"no report printer was free within {wait_s:g} s; try again shortly", retry_after_s=BUSY_RETRY_S
            ) from None
        except BaseException:
            if waiter.done() and not waiter.cancelled():  # handed a printer just as the request went away
                self._release()
            raise
        finally:
            with contextlib.suppress(ValueError):
                self._waiting.remove(waiter)

    def _take(self) -> None:
        self._running += 1
        self._peak = max(self._peak, self._running)

    def _release(self) -> None:
        """The printer passes to the longest waiting request, or is free."""
        self._running -= 1
        while self._waiting:
            waiter = self._waiting.popleft()
            if not waiter.done():
                self._take()
                waiter.set_result(None)
                return


class Ticket:
    """A reserved place in a :class:`RenderPool`'s line."""

    def __init__(self, pool: RenderPool) -> None:
        self._pool = pool

    @contextlib.asynccontextmanager
    async def printer(self, *, wait_s: float) -> AsyncIterator[None]:
        """A printer, once one is free: :class:`PrinterBusy` when none is within ``wait_s``."""
        await self._pool._acquire(wait_s)
        try:
            yield
        finally:
            self._pool._release()
