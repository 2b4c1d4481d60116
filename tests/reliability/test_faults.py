"""Faults: SIGKILL of the API, the worker and a gateway at seeded random moments during the load, and a
PostgreSQL restart; SIGKILL of the API on SQLite during heavy ingest.

Criteria (issue 7): after recovery every acknowledged frame is stored exactly
once, every window is analysed exactly once (one result per window, nothing
duplicated), every alert is delivered at least once and deduplicated by its
``webhook-id`` at a real receiver; on SQLite ``PRAGMA integrity_check`` is
``ok`` and nothing acknowledged is missing.  Duration of the PostgreSQL run:
``CAREWATCH_RELIABILITY_FAULT_S`` (default 45 s).  See ``harness.py``.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import threading
import time
from collections import Counter
from datetime import datetime, timedelta, timezone

import httpx
import numpy as np
import pytest
from sqlalchemy import text

from carewatch.store.db import Database
from harness import PY, Site, free_port, wait_for

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
FAULT_S = float(os.environ.get("CAREWATCH_RELIABILITY_FAULT_S", "45"))
BOARDS = int(os.environ.get("CAREWATCH_RELIABILITY_BOARDS", "500"))
WINDOW_S = 30
SEED = int(os.environ.get("CAREWATCH_RELIABILITY_SEED", "7"))  # the fault schedule (kinds, order, moments)
WORKER_ENV = {"CAREWATCH_WORKER_WINDOW_S": str(WINDOW_S), "CAREWATCH_WORKER_CONTEXT_S": "5",
              "CAREWATCH_WORKER_READY_GRACE_S": "3", "CAREWATCH_WORKER_REOPEN_DELAY_S": "1",
              "CAREWATCH_WORKER_LEASE_S": "10", "CAREWATCH_WORKER_POLL_S": "0.2", "CAREWATCH_WORKER_PLAN_S": "1",
              "CAREWATCH_WORKER_OFFLINE_CHECK_S": "3600", "CAREWATCH_WORKER_HEARTBEAT_S": "1",
              "CAREWATCH_WEBHOOK_POLL_S": "0.2"}


def restart_postgres() -> float:
    t0 = time.perf_counter()
    version = sorted(os.listdir("/etc/postgresql"))[-1]
    subprocess.run(["pg_ctlcluster", "--skip-systemctl-redirect", version, "main", "restart"], check=True, timeout=120,
                   capture_output=True)
    return time.perf_counter() - t0


def q(url, sql):
    db = Database(url)
    try:
        with db.session() as s:
            return s.execute(text(sql)).all()
    finally:
        db.dispose()


@pytest.fixture
def pg(postgres_url):
    from conftest import _truncate

    _truncate(postgres_url)
    return postgres_url


@pytest.mark.postgres
@pytest.mark.timeout(FAULT_S + 480)
def test_sigkill_api_worker_gateway_and_postgres_restart_during_load(pg, tmp_path, procs):
    site = Site(pg, tmp_path, procs, boards=BOARDS, duration_s=FAULT_S, seed=1, worker_env=WORKER_ENV, subscribed=10)
    site.setup()
    site.start(worker=True)
    rng = np.random.default_rng(SEED)
    kinds = list(rng.permutation(["api", "worker", "gateway", "postgres"]))
    slots = np.linspace(0.15, 0.75, len(kinds)) * FAULT_S
    times = slots + rng.uniform(0, 0.1 * FAULT_S, len(kinds))  # seeded moments, a few seconds apart
    log = []
    n_worker = 0
    try:
        for kind, at in zip(kinds, times):
            time.sleep(max(0.0, site.t_start + at - time.time()))
            t = round(time.time() - site.t_start, 1)
            if kind == "api":
                procs.kill_group(site.api)
                time.sleep(rng.uniform(0.5, 2.0))
                t0 = time.perf_counter()
                site.start_api()
                kind = f"api (up again after {time.perf_counter() - t0:.1f} s)"
            elif kind == "worker":
                procs.kill_group(site.worker)
                time.sleep(rng.uniform(0.5, 2.0))
                n_worker += 1
                site.worker = site.start_worker(n_worker)
            elif kind == "gateway":
                g = int(rng.integers(0, site.gateways))
                procs.kill_group(site.gw[g])
                time.sleep(rng.uniform(0.5, 2.0))
                site.start_gateway(g)
                kind = f"gateway{g}"
            else:
                kind = f"postgres (restart {restart_postgres():.1f} s)"
            log.append((t, f"SIGKILL {kind}" if not kind.startswith("postgres") else kind))
    finally:
        print(f"\n[faults] seed {SEED}: " + "; ".join(f"t={t:.1f} s {what}" for t, what in log))
    assert len(log) == 4 and all(t < FAULT_S for t, _ in log), "every fault strikes while the boards stream"
    site.wait_reports(FAULT_S + 180)
    intact, summaries = site.sent()
    expected = sum(len(v) for v in intact.values())
    wait_for(lambda: site.stored_total() >= expected, 240, f"{expected} intact frames stored", 1.0)
    t_stored = time.time()
    records = site.stop_dashboard()
    result = site.verify_frames(intact)
    print(f"[faults] {BOARDS} boards, {FAULT_S:.0f} s: frames generated {sum(s['frames_generated'] for s in summaries)}, "
          f"intact (acknowledged by the link) {expected}, stored {result['frames']} "
          f"(all stored {t_stored - site.t_start - FAULT_S:.1f} s after the boards stopped)")
    assert not result["problems"], result["problems"][:10]
    assert result["frames"] == expected and result["duplicate_chunks"] == 0

    # windows: wait until every window is analysed and nothing changes any more
    def settled(state={"last": None, "since": 0.0}):
        rows = q(pg, "SELECT count(*), count(*) FILTER (WHERE status <> 'done'), coalesce(sum(revision), 0), "
                     "coalesce(sum(completed_runs), 0) FROM analysis_windows")[0]
        if rows[1] or rows[0] == 0:
            state["last"] = None
            return False
        if rows != state["last"]:
            state["last"], state["since"] = rows, time.time()
            return False
        return time.time() - state["since"] > 8 and time.time() - t_stored > WINDOW_S + 10

    wait_for(settled, 300, "every window analysed", 1.0)
    (n_win, n_dup_win, n_res, n_orphan, n_runs, n_multi, n_failed), = q(pg, """
        SELECT (SELECT count(*) FROM analysis_windows),
               (SELECT count(*) FROM (SELECT device_id, start_at FROM analysis_windows GROUP BY 1, 2 HAVING count(*) > 1) d),
               (SELECT count(*) FROM window_results r JOIN analysis_windows w ON w.id = r.window_id),
               (SELECT count(*) FROM analysis_windows w WHERE NOT EXISTS (SELECT 1 FROM window_results r WHERE r.window_id = w.id)),
               (SELECT sum(completed_runs) FROM analysis_windows),
               (SELECT count(*) FROM analysis_windows WHERE completed_runs > 1),
               (SELECT count(*) FROM analysis_windows WHERE status = 'failed')""")
    dup_bouts = q(pg, "SELECT count(*) FROM (SELECT window_id, start_at FROM bouts GROUP BY 1, 2 HAVING count(*) > 1) d")[0][0]
    dup_events = q(pg, "SELECT count(*) FROM (SELECT patient_id, kind, at FROM detected_events GROUP BY 1, 2, 3 "
                       "HAVING count(*) > 1) d")[0][0]
    dup_alerts = q(pg, "SELECT count(*) FROM (SELECT patient_id, kind, start_at FROM alerts GROUP BY 1, 2, 3 "
                       "HAVING count(*) > 1) d")[0][0]
    print(f"[faults] windows {n_win} ({WINDOW_S} s), results {n_res}, without result {n_orphan}, duplicate windows "
          f"{n_dup_win}, failed {n_failed}; analysis runs {n_runs} ({n_multi} windows re-analysed after a kill or a "
          f"late chunk, results replaced); duplicate bouts {dup_bouts}, events {dup_events}, alerts {dup_alerts}")
    assert n_win > 0 and n_res == n_win and n_orphan == 0 and n_dup_win == 0 and n_failed == 0
    assert dup_bouts == 0 and dup_events == 0 and dup_alerts == 0

    # alerts of the subscribed patients: every one delivered at least once, deduplicated by webhook-id
    patients = ",".join(str(r.patient) for r in site.receivers)
    wait_for(lambda: not q(pg, f"SELECT 1 FROM webhook_deliveries d JOIN webhook_subscriptions s ON s.id = d.subscription_id "
                              f"WHERE s.patient_id IN ({patients}) AND d.status <> 'succeeded' LIMIT 1"), 120,
             "every delivery done", 0.5)
    alerts = q(pg, f"SELECT a.id, a.kind, a.patient_id, d.message_id FROM alerts a LEFT JOIN webhook_deliveries d "
                   f"ON d.alert_id = a.id WHERE a.patient_id IN ({patients}) AND a.notify")
    received = [r for rec in site.receivers for r in rec.received]
    by_id: dict[str, list] = {}
    for r in received:
        by_id.setdefault(r["id"], []).append(r)
    for rec in site.receivers:
        rec.stop()
    undelivered = [a for a in alerts if a.message_id is None or a.message_id not in by_id]
    verified = all(r["verified"] for rs in by_id.values() for r in rs)
    same_body = all(len({r["body"] for r in rs}) == 1 for rs in by_id.values())
    print(f"[faults] alerts to subscribed relatives {len(alerts)} ({dict(Counter(a.kind for a in alerts))}); "
          f"webhook requests received {len(received)}, distinct webhook-ids {len(by_id)}, "
          f"redelivered ids {sum(1 for rs in by_id.values() if len(rs) > 1)}; undelivered {len(undelivered)}")
    dash = site.dashboard_figures(records)
    print(f"[faults] dashboards (errors while the API was killed or PostgreSQL restarting): {dash}")
    assert alerts, "no alert raised: the fall boards should have fallen"
    assert not undelivered, undelivered[:5]
    assert verified and same_body
    with httpx.Client(base_url=f"http://127.0.0.1:{site.api_port}", timeout=10,
                      headers={"authorization": f"Bearer {site.token}"}) as client:  # recovered: the API answers again
        for spec in site.board_specs[:5]:
            assert client.get("/api/v1/patients").status_code == 200
            assert client.get(f"/api/v1/patients/{spec['patient']}/speed?resolution_s=60").status_code == 200


# --- SQLite -----------------------------------------------------------------------------------------


@pytest.mark.timeout(300)
def test_sqlite_sigkill_during_heavy_ingest_integrity_and_nothing_acknowledged_missing(tmp_path, procs):
    """Remote gateways (two client threads) post binary batches of 50 boards as fast as the server takes
    them into ``carewatch serve --workers 2`` on SQLite; the server is SIGKILLed at two seeded moments
    (restarted in between, unacknowledged batches resent).  After each kill: ``PRAGMA integrity_check``
    is ``ok`` and every acknowledged batch is stored; at the end every frame exactly once."""
    from carewatch.ingest import batch
    from carewatch.store import migrate, queries

    url = f"sqlite:///{tmp_path / 'carewatch.sqlite'}"
    migrate.upgrade(url)
    db = Database(url)
    n_boards, per_batch_s, fs = 50, 2.0, 162.0
    radios = [0x5100 + b for b in range(n_boards)]
    with db.write() as s:
        ids = {r: queries.register_device(s, serial_number=f"SQ-{r:x}", radio_id=r, separation_m=0.1).id for r in radios}
        _, key = queries.create_api_key(s, b"reliability-pepper", label="gw")
    db.dispose()
    t_base = datetime.now(timezone.utc).replace(microsecond=0) - timedelta(hours=3)
    n_per = int(per_batch_s * fs)

    def counts(r, k):  # deterministic samples of batch k of board r
        i = np.arange(k * n_per, (k + 1) * n_per)[:, None]
        return ((512 + (i * (np.arange(6) + 1) * 7 + r * 13) % 301 - 150)).astype(np.int16)

    def body(k):
        return batch.encode_binary([batch.Block(r, k * n_per, t_base + timedelta(seconds=k * per_batch_s), counts(r, k))
                                    for r in radios])

    port = free_port()
    env = {"DATABASE_URL": url, "CAREWATCH_SECRET_KEY": "reliability-pepper", "CAREWATCH_DATA_DIR": str(tmp_path / "data"),
           "CAREWATCH_MIGRATE_ON_START": "false"}
    acked: set[int] = set()
    lock = threading.Lock()
    next_k = [0]
    rng = np.random.default_rng(11)
    figures = []

    def poster(stop):
        with httpx.Client(timeout=30) as c:
            while not stop.is_set():
                with lock:
                    k = next_k[0]
                    next_k[0] += 1
                try:
                    r = c.post(f"http://127.0.0.1:{port}/api/v1/ingest", content=body(k),
                               headers={"content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"})
                except httpx.HTTPError:
                    with lock:  # not acknowledged: resend in the next life
                        pending.append(k)
                    continue
                assert r.status_code == 200, r.text
                with lock:
                    acked.add(k)

    def integrity():
        con = sqlite3.connect(tmp_path / "carewatch.sqlite", timeout=30)
        try:
            return con.execute("PRAGMA integrity_check").fetchall()
        finally:
            con.close()

    def stored_batches():
        db = Database(url)
        got = {}
        with db.session() as s:
            for r in radios:
                f = queries.load_frames(s, ids[r], datetime(2000, 1, 1, tzinfo=timezone.utc), datetime(2100, 1, 1, tzinfo=timezone.utc))
                got[r] = f
        db.dispose()
        return got

    def check(acknowledged):
        got = stored_batches()
        for r in radios:
            f = got[r]
            assert np.all(np.diff(f.seq) > 0), f"board {r:#x}: a frame stored twice"
            have = set((f.seq // n_per).tolist())
            missing = sorted(acknowledged - have)
            assert not missing, f"board {r:#x}: acknowledged batches {missing[:5]} missing"
            for k in acknowledged:
                sel = (f.seq >= k * n_per) & (f.seq < (k + 1) * n_per)
                assert sel.sum() == n_per and np.array_equal(f.counts[sel].reshape(n_per, -1), counts(r, k)), (r, k)
        return got

    pending: list[int] = []
    for life in range(2):
        api = procs.start(f"api{life}", [PY, "-m", "carewatch", "serve", "--port", str(port), "--workers", "2",
                                         "--log-level", "warning"], env=env)
        wait_for(lambda: _ok(port), 90, "the API on SQLite")
        with lock:  # resend what the previous life never acknowledged
            resend, pending[:] = sorted(set(pending) - acked), []
        for k in resend:
            assert httpx.post(f"http://127.0.0.1:{port}/api/v1/ingest", content=body(k), timeout=30, headers={
                "content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"}).status_code == 200
            acked.add(k)
        stop = threading.Event()
        threads = [threading.Thread(target=poster, args=(stop,), daemon=True) for _ in range(2)]
        before, t0 = len(acked), time.perf_counter()
        for t in threads:
            t.start()
        wait_for(lambda: len(acked) > before + 2, 60, "ingest under way", 0.05)
        time.sleep(rng.uniform(0.2, 2.0))  # seeded moment in the middle of heavy ingest
        procs.kill_group(api)
        dt = time.perf_counter() - t0
        stop.set()
        for t in threads:
            t.join(40)
        result = integrity()
        with lock:
            snapshot = set(acked)
        check(snapshot)
        frames = (len(snapshot) - before) * n_per * n_boards
        figures.append(f"life {life}: killed after {dt:.1f} s, {len(snapshot) - before} batches acknowledged "
                       f"({frames / dt:,.0f} frames/s), not acknowledged (resent next life) {len(set(pending) - snapshot)}, integrity_check {result}")
        assert result == [("ok",)], result
    api = procs.start("api-final", [PY, "-m", "carewatch", "serve", "--port", str(port), "--workers", "1",
                                    "--log-level", "warning"], env=env)
    wait_for(lambda: _ok(port), 90, "the API on SQLite")
    for k in sorted(set(pending) - acked):
        assert httpx.post(f"http://127.0.0.1:{port}/api/v1/ingest", content=body(k), timeout=30, headers={
            "content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"}).status_code == 200
        acked.add(k)
    procs.stop(api)
    got = check(acked)
    total = sum(len(f.seq) for f in got.values())
    print("\n[sqlite] " + "\n[sqlite] ".join(figures))
    print(f"[sqlite] final: {len(acked)} batches x {n_boards} boards x {n_per} frames; stored {total} frames, "
          f"each once; integrity_check {integrity()}")
    assert total == len(acked) * n_per * n_boards
    assert integrity() == [("ok",)]


def _ok(port) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False
