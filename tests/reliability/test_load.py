"""Load: 500 simulated boards streaming through gateways into the API on PostgreSQL while 20 dashboards
(each its own nurse session) poll.

Criteria (issue 7): every frame the boards sent intact is stored exactly
once, and every dashboard poll is answered without an error.  How fast they are
answered is printed, not asserted: on two cores shared by 500 boards' ingest,
the worker and PostgreSQL, the tail is decided by how the machine schedules (a
clean clone failed a 2 s bound at load 9), so latency targets are checked by
``carewatch bench api`` and reported in docs/benchmarks.md.  The first round
(``DASHBOARD_POLL_S``) is sent while every process of the site starts at once
and is printed apart.  Duration:
``CAREWATCH_RELIABILITY_LOAD_S`` (default 300 s, the issue's five minutes; shorter for a quick
local run).
See ``harness.py`` for what stands in for what.
"""

from __future__ import annotations

import os
import time

import pytest

from tests.reliability.harness import DASHBOARD_POLL_S, Site, wait_for

pytestmark = [pytest.mark.reliability, pytest.mark.postgres, pytest.mark.slow]
LOAD_S = float(os.environ.get("CAREWATCH_RELIABILITY_LOAD_S", "300"))
BOARDS = int(os.environ.get("CAREWATCH_RELIABILITY_BOARDS", "500"))


@pytest.fixture
def pg(postgres_url):
    from tests.support.fixtures import truncate_all

    truncate_all(postgres_url)
    return postgres_url


@pytest.mark.timeout(LOAD_S + 420)
def test_500_boards_through_gateways_with_20_dashboards(pg, tmp_path, procs):
    site = Site(
        pg,
        tmp_path,
        procs,
        boards=BOARDS,
        duration_s=LOAD_S,
        subscribed=0,
        worker_env={
            "CAREWATCH_WORKER_WINDOW_S": "60",
            "CAREWATCH_WORKER_CONTEXT_S": "10",
            "CAREWATCH_WORKER_READY_GRACE_S": "5",
            "CAREWATCH_WORKER_POLL_S": "0.2",
            "CAREWATCH_WORKER_OFFLINE_CHECK_S": "3600",
        },
    )
    site.setup()
    site.start(worker=True)
    site.wait_reports(LOAD_S + 180)
    t_sent = time.time()
    intact, summaries = site.sent()
    expected = sum(len(v) for v in intact.values())
    wait_for(lambda: site.stored_total() >= expected, 180, f"{expected} intact frames stored", 1.0)
    t_stored = time.time()
    cpu = site.cpu_seconds()
    records = site.stop_dashboard()
    for g in site.gw.values():
        assert procs.stop(g, 30) == 0, procs.tail(g.name)
    result = site.verify_frames(intact)
    dash = site.dashboard_figures(records, since=site.t_start + DASHBOARD_POLL_S)
    first_round = site.dashboard_figures([r for r in records if r[0] < site.t_start + DASHBOARD_POLL_S])
    elapsed = max(s["elapsed_s"] for s in summaries)
    generated = sum(s["frames_generated"] for s in summaries)
    print(
        f"\n[load] {BOARDS} boards, {site.gateways} gateways (pty links, HTTP to `carewatch serve --workers 2` on "
        f"PostgreSQL), {site.loadgens} load generators, worker on, {LOAD_S:.0f} s; setup {site.setup_s:.1f} s"
    )
    print(
        f"[load] frames generated {generated} ({generated / elapsed:,.0f} frames/s offered), lost on the radio "
        f"{sum(s['frames_lost'] for s in summaries)}, corrupted {sum(s['frames_corrupted'] for s in summaries)}, "
        f"intact {expected}; stored {result['frames']} in {result['chunks']} chunks; "
        f"stored {expected / (t_stored - site.t_start):,.0f} frames/s end to end; "
        f"links drained {max(s['drain_s'] for s in summaries):.1f} s after the boards stopped, last frame stored "
        f"{t_stored - t_sent:.1f} s after that"
    )
    backlog = max(s["max_backlog_bytes"] for s in summaries)
    print(
        f"[load] generator tick lag max {max(s['tick_lag_max_s'] for s in summaries):.3f} s; largest backlog waiting "
        f"to enter a link (gateway reading behind) {backlog / 1e6:.1f} MB = {backlog / (20 * 162 * BOARDS / site.gateways):.0f} s "
        f"of that link's boards; load average {tuple(round(x, 1) for x in os.getloadavg())}"
    )
    print(f"[load] CPU seconds by process kind over the run: {cpu}")
    print(f"[load] dashboard patient list {dash['patients']}")
    print(f"[load] dashboard speed 24 h   {dash['speed']}")
    print(f"[load] first round of polls (the site starting): {first_round}")
    assert all(s["drained"] for s in summaries)
    assert not result["problems"], result["problems"][:10]
    assert result["frames"] == expected and result["duplicate_chunks"] == 0
    # Every poll answered, none failed; how fast is the benchmarks' to say (`carewatch bench api`,
    # docs/benchmarks.md): a latency bound here would measure how the CI machine schedules.
    for kind in ("patients", "speed"):
        assert dash[kind]["n"] > 0 and dash[kind]["errors"] == 0, dash
        assert first_round[kind]["errors"] == 0, first_round
