"""The render pool on a real event loop: one printer, a short line, one PDF per account, the printer passed on."""

from __future__ import annotations

import asyncio

import pytest

from carewatch.errors import ThrottledError
from carewatch.reports.pool import PoolState, PrinterBusy, RenderPool


async def _hold(pool: RenderPool, user: int, release: asyncio.Event, log: list[int], wait_s: float = 30) -> None:
    async with pool.reserve(user) as ticket, ticket.printer(wait_s=wait_s):
        log.append(user)
        await release.wait()


def test_renders_run_one_at_a_time_in_the_order_they_came():
    async def main():
        pool, release, log = RenderPool(concurrency=1, queue=2), asyncio.Event(), []
        tasks = [asyncio.create_task(_hold(pool, u, release, log)) for u in (1, 2, 3)]
        await asyncio.sleep(0)
        assert log == [1] and pool.state().running == 1 and pool.state().waiting == 2
        with pytest.raises(PrinterBusy):  # the line is full
            async with pool.reserve(4):
                pass
        with pytest.raises(ThrottledError):  # their PDF is waiting already
            async with pool.reserve(3):
                pass
        release.set()
        await asyncio.gather(*tasks)
        assert log == [1, 2, 3] and pool.state().running == 0 and pool.state().peak_running == 1

    asyncio.run(main())


def test_a_waiter_that_gives_up_leaves_the_line_and_the_printer_passes_on():
    async def main():
        pool, release, log = RenderPool(concurrency=1, queue=3), asyncio.Event(), []
        first = asyncio.create_task(_hold(pool, 1, release, log))
        await asyncio.sleep(0)
        with pytest.raises(PrinterBusy):
            await _hold(pool, 2, release, log, wait_s=0.01)
        gone = asyncio.create_task(_hold(pool, 3, release, log))
        after = asyncio.create_task(_hold(pool, 4, release, log))
        await asyncio.sleep(0)
        gone.cancel()  # the client went away while waiting
        await asyncio.gather(gone, return_exceptions=True)
        assert pool.state().waiting == 1
        release.set()
        await asyncio.gather(first, after)
        assert log == [1, 4] and pool.state() == PoolState(0, 0, 1)
        async with pool.reserve(3) as ticket, ticket.printer(wait_s=1):  # nothing was left behind
            assert pool.state().running == 1

    asyncio.run(main())


def test_two_printers_run_two_at_once():
    async def main():
        pool, release, log = RenderPool(concurrency=2, queue=0), asyncio.Event(), []
        tasks = [asyncio.create_task(_hold(pool, u, release, log)) for u in (1, 2)]
        await asyncio.sleep(0)
        assert sorted(log) == [1, 2]
        with pytest.raises(PrinterBusy):  # no line at all
            async with pool.reserve(3):
                pass
        release.set()
        await asyncio.gather(*tasks)
        assert pool.state().peak_running == 2

    asyncio.run(main())
