"""Faults: SIGKILL of the API, the worker and a gateway at seeded random moments during the load, and a
PostgreSQL restart; on SQLite, SIGKILL of the API during heavy HTTP ingest and of gateways writing straight
into the database during heavy ingest from simulated boards over ptys.

Criteria (issue 7): after recovery every acknowledged frame is stored exactly
once, every window is analysed exactly once (one result per window, nothing
duplicated), every alert message (the alert and its follow-ups) is delivered at least once and deduplicated by its
``webhook-id`` at a real receiver; on SQLite ``PRAGMA integrity_check`` is
``ok`` and nothing acknowledged is missing.  Duration of the PostgreSQL run:
``CAREWATCH_RELIABILITY_FAULT_S`` (default 45 s).  See ``harness.py``.

Redeliveries are made to happen, not hoped for: the relatives' receivers
(:class:`FlakyReceiver`, real HTTP servers) record and verify the first
attempt of some deliveries and then fail it — the worker sending it is
SIGKILLed while the POST waits for its answer (the attempt is never recorded,
the lease runs out, the next worker life sends it again), or the receiver
answers 500, drops the connection without an answer, or stalls past the
client's timeout — so the same ``webhook-id`` arrives more than once.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import threading
import time
from collections import Counter
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np
import pytest
from sqlalchemy import text

from carewatch.devices import repository as devices_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.store.db import Database
from carewatch.webhooks.enums import EventType
from carewatch.webhooks.listen import Receiver
from tests.reliability.harness import FAR, PY, Site, free_port, wait_for

pytestmark = [pytest.mark.reliability, pytest.mark.slow]
FAULT_S = float(os.environ.get("CAREWATCH_RELIABILITY_FAULT_S", "45"))
BOARDS = int(os.environ.get("CAREWATCH_RELIABILITY_BOARDS", "500"))
WINDOW_S = 30
SEED = int(os.environ.get("CAREWATCH_RELIABILITY_SEED", "7"))  # the fault schedule (kinds, order, moments)
WORKER_ENV = {
    "CAREWATCH_WORKER_WINDOW_S": str(WINDOW_S),
    "CAREWATCH_WORKER_CONTEXT_S": "5",
    "CAREWATCH_WORKER_READY_GRACE_S": "3",
    "CAREWATCH_WORKER_REOPEN_DELAY_S": "1",
    "CAREWATCH_WORKER_LEASE_S": "10",
    "CAREWATCH_WORKER_POLL_S": "0.2",
    "CAREWATCH_WORKER_PLAN_S": "1",
    "CAREWATCH_WORKER_OFFLINE_CHECK_S": "3600",
    "CAREWATCH_WORKER_HEARTBEAT_S": "1",
    "CAREWATCH_WEBHOOK_POLL_S": "0.2",
    # Each alert is checked to reach its relative exactly once; on a slow machine a fall left unacknowledged
    # for the default 5 min would also be re-notified (escalation, tested in tests/alerts and tests/worker).
    "CAREWATCH_ALERTS_ESCALATE_CRITICAL_AFTER_S": "86400",
    "CAREWATCH_ALERTS_ESCALATE_WARNING_AFTER_S": "86400",
}
# Webhooks: a short client timeout (the stalling receiver outlasts it; the lease of a claimed delivery is
# timeout + 30 s) and the production schedule's first two steps (at once, 5 s) with short later ones.
WEBHOOK_TIMEOUT_S = 2.0
WORKER_ENV |= {
    "CAREWATCH_WEBHOOK_TIMEOUT_S": str(WEBHOOK_TIMEOUT_S),
    "CAREWATCH_WEBHOOK_RETRY_SCHEDULE_S": "[0, 5, 10, 20, 30, 60]",
}
FLAKY_MODES = ("kill-worker", "500", "drop", "stall")


class FlakyHooks:
    """Decides, over all receivers in order of first arrival, which deliveries fail their first attempt.

    The first webhook-id: its sender (the worker) is SIGKILLed while the POST waits for the answer.
    The next three: answered 500, connection dropped without an answer, stalled past the client's
    timeout.  After that every other id fails its first attempt (500 / drop / stall in turn).
    """

    def __init__(self, kill_worker) -> None:
        self.kill_worker = kill_worker
        self.lock = threading.Lock()
        self.arrivals: Counter = Counter()
        self.first: list[str] = []
        self.mode: dict[str, str] = {}

    def first_attempt_mode(self, message_id: str) -> str | None:
        with self.lock:
            self.arrivals[message_id] += 1
            if self.arrivals[message_id] > 1:
                return None
            k = len(self.first)
            self.first.append(message_id)
            if k < len(FLAKY_MODES):
                mode = FLAKY_MODES[k]
            elif k % 2 == 0:
                mode = FLAKY_MODES[1 + (k // 2) % 3]
            else:
                return None
            self.mode[message_id] = mode
            return mode


class FlakyReceiver(Receiver):
    """A relative's endpoint that records (and verifies) a request before failing it as ``hooks`` says."""

    def __init__(self, secret, hooks: FlakyHooks) -> None:
        super().__init__(secret)
        self.hooks = hooks

    def _handle(self, handler, body: bytes) -> None:
        from standardwebhooks import Webhook, WebhookVerificationError

        headers = {k.lower(): v for k, v in handler.headers.items()}
        mode = self.hooks.first_attempt_mode(headers.get("webhook-id"))
        if mode is None:
            return super()._handle(handler, body)
        record = {
            "id": headers.get("webhook-id"),
            "timestamp": headers.get("webhook-timestamp"),
            "body": body,
            "at": time.time(),
            "verified": False,
            "payload": None,
            "failed": mode,
        }
        try:
            record["payload"] = Webhook(self.secret).verify(body, headers)
            record["verified"] = True
        except (WebhookVerificationError, ValueError):
            pass
        with self.lock:
            self.received.append(record)
        handler.close_connection = True
        try:
            if mode == "500":
                self._answer(handler, 500, b"relative's server error")
            elif mode == "stall":
                time.sleep(WEBHOOK_TIMEOUT_S + 1.5)  # the client has given up by now
                self._answer(handler, 204, b"")
            elif mode == "kill-worker":
                self.hooks.kill_worker()  # the sender dies before it sees an answer
                self._answer(handler, 204, b"")
            else:  # "drop": close the connection without answering
                handler.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass


class WorkerLives:
    """The worker process, killed and restarted from the fault schedule and from a receiver's thread."""

    def __init__(self, site, procs) -> None:
        self.site, self.procs = site, procs
        self.lock = threading.Lock()
        self.n = 0
        self.hook_kills: list[float] = []

    def restart(self, pause_s: float = 0.0, *, from_hook: bool = False) -> None:
        with self.lock:
            self.procs.kill_group(self.site.worker)
            if from_hook:
                self.hook_kills.append(round(time.time() - self.site.t_start, 1))
            time.sleep(pause_s)
            self.n += 1
            self.site.worker = self.site.start_worker(self.n)


def restart_postgres() -> float:
    t0 = time.perf_counter()
    version = sorted(os.listdir("/etc/postgresql"))[-1]
    subprocess.run(
        ["pg_ctlcluster", "--skip-systemctl-redirect", version, "main", "restart"],
        check=True,
        timeout=120,
        capture_output=True,
    )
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
    from tests.support.fixtures import truncate_all

    truncate_all(postgres_url)
    return postgres_url


@pytest.mark.postgres
@pytest.mark.timeout(FAULT_S + 480)
def test_sigkill_api_worker_gateway_and_postgres_restart_during_load(pg, tmp_path, procs):
    site = Site(pg, tmp_path, procs, boards=BOARDS, duration_s=FAULT_S, seed=1, worker_env=WORKER_ENV, subscribed=10)
    lives = WorkerLives(site, procs)
    hooks = FlakyHooks(lambda: lives.restart(from_hook=True))
    site.receiver_factory = lambda secret: FlakyReceiver(secret, hooks)
    site.setup()
    site.start(worker=True)
    rng = np.random.default_rng(SEED)
    kinds = list(rng.permutation(["api", "worker", "gateway", "postgres"]))
    slots = np.linspace(0.15, 0.75, len(kinds)) * FAULT_S
    times = slots + rng.uniform(0, 0.1 * FAULT_S, len(kinds))  # seeded moments, a few seconds apart
    log = []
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
                lives.restart(rng.uniform(0.5, 2.0))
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
    print(
        f"[faults] {BOARDS} boards, {FAULT_S:.0f} s: frames generated {sum(s['frames_generated'] for s in summaries)}, "
        f"intact (acknowledged by the link) {expected}, stored {result['frames']} "
        f"(all stored {t_stored - site.t_start - FAULT_S:.1f} s after the boards stopped)"
    )
    assert not result["problems"], result["problems"][:10]
    assert result["frames"] == expected and result["duplicate_chunks"] == 0

    # windows: wait until every window is analysed and nothing changes any more
    state = {"last": None, "since": 0.0}

    def settled():
        rows = q(
            pg,
            "SELECT count(*), count(*) FILTER (WHERE status <> 'done'), coalesce(sum(revision), 0), "
            "coalesce(sum(completed_runs), 0) FROM analysis_windows",
        )[0]
        if rows[1] or rows[0] == 0:
            state["last"] = None
            return False
        if rows != state["last"]:
            state["last"], state["since"] = rows, time.time()
            return False
        return time.time() - state["since"] > 8 and time.time() - t_stored > WINDOW_S + 10

    try:
        wait_for(settled, 300, "every window analysed", 1.0)
    except AssertionError as exc:  # say where it is stuck: the worker's threads and what PostgreSQL waits on
        os.kill(site.worker.pid, signal.SIGUSR1)
        time.sleep(1.0)
        busy = q(
            pg,
            "SELECT pid, state, wait_event_type, wait_event, now() - xact_start, left(query, 200) "
            "FROM pg_stat_activity WHERE datname = current_database() AND state <> 'idle' "
            "AND pid <> pg_backend_pid()",
        )
        stuck = q(
            pg,
            "SELECT id, status, revision, claimed_revision, attempts, completed_runs, lease_expires_at, error "
            "FROM analysis_windows WHERE status <> 'done' ORDER BY id LIMIT 10",
        )
        raise AssertionError(
            f"{exc}; windows not done {stuck}; busy connections {busy}; worker log:\n"
            f"{procs.tail(f'worker{lives.n}', 12000)}"
        ) from None
    ((n_win, n_dup_win, n_res, n_orphan, n_runs, n_multi, n_failed),) = q(
        pg,
        """
        SELECT (SELECT count(*) FROM analysis_windows),
               (SELECT count(*) FROM (SELECT device_id, start_at FROM analysis_windows GROUP BY 1, 2 HAVING count(*) > 1) d),
               (SELECT count(*) FROM window_results r JOIN analysis_windows w ON w.id = r.window_id),
               (SELECT count(*) FROM analysis_windows w WHERE NOT EXISTS (SELECT 1 FROM window_results r WHERE r.window_id = w.id)),
               (SELECT sum(completed_runs) FROM analysis_windows),
               (SELECT count(*) FROM analysis_windows WHERE completed_runs > 1),
               (SELECT count(*) FROM analysis_windows WHERE status = 'failed')""",
    )
    dup_bouts = q(
        pg, "SELECT count(*) FROM (SELECT window_id, start_at FROM bouts GROUP BY 1, 2 HAVING count(*) > 1) d"
    )[0][0]
    dup_events = q(
        pg,
        "SELECT count(*) FROM (SELECT patient_id, kind, at FROM detected_events GROUP BY 1, 2, 3 "
        "HAVING count(*) > 1) d",
    )[0][0]
    dup_alerts = q(
        pg,
        "SELECT count(*) FROM (SELECT patient_id, kind, start_at FROM alerts GROUP BY 1, 2, 3 HAVING count(*) > 1) d",
    )[0][0]
    print(
        f"[faults] windows {n_win} ({WINDOW_S} s), results {n_res}, without result {n_orphan}, duplicate windows "
        f"{n_dup_win}, failed {n_failed}; analysis runs {n_runs} ({n_multi} windows re-analysed after a kill or a "
        f"late chunk, results replaced); duplicate bouts {dup_bouts}, events {dup_events}, alerts {dup_alerts}"
    )
    assert n_win > 0 and n_res == n_win and n_orphan == 0 and n_dup_win == 0 and n_failed == 0
    assert dup_bouts == 0 and dup_events == 0 and dup_alerts == 0

    # messages about the alerts of the subscribed patients (the alert, then follow-ups such as a sensor_offline
    # raised before a board's first frame and resolved when frames came): each delivered at least once, and
    # after deduplicating by webhook-id each (event, alert) kept exactly once
    patients = ",".join(str(r.patient) for r in site.receivers)
    wait_for(
        lambda: (
            not q(
                pg,
                f"SELECT 1 FROM webhook_deliveries d JOIN webhook_subscriptions s ON s.id = d.subscription_id "
                f"WHERE s.patient_id IN ({patients}) AND d.status <> 'succeeded' LIMIT 1",
            )
        ),
        120,
        "every delivery done",
        0.5,
    )
    alerts = q(
        pg,
        f"SELECT a.id, a.kind, a.patient_id, d.message_id, d.event_type FROM alerts a LEFT JOIN webhook_deliveries d "
        f"ON d.alert_id = a.id WHERE a.patient_id IN ({patients}) AND a.notify",
    )
    attempts = {
        m: (n, codes, errors)
        for m, n, codes, errors in q(
            pg,
            f"""
        SELECT d.message_id, count(t.id), array_agg(t.status_code ORDER BY t.attempt), array_agg(t.error ORDER BY t.attempt)
        FROM webhook_deliveries d JOIN webhook_subscriptions s ON s.id = d.subscription_id
        LEFT JOIN webhook_attempts t ON t.delivery_id = d.id WHERE s.patient_id IN ({patients}) GROUP BY 1""",
        )
    }
    for rec in site.receivers:
        rec.stop()
    received = [r for rec in site.receivers for r in rec.received]
    by_id: dict[str, list] = {}
    for r in received:
        by_id.setdefault(r["id"], []).append(r)
    undelivered = [a for a in alerts if a.message_id is None or a.message_id not in by_id]
    verified = all(r["verified"] for rs in by_id.values() for r in rs)
    same_body = all(len({r["body"] for r in rs}) == 1 for rs in by_id.values())
    redelivered = {m: len(rs) for m, rs in by_id.items() if len(rs) > 1}
    # what the relative keeps after deduplicating by webhook-id: one message per id; each (event, alert) once
    kept = Counter((body["type"], body["data"]["id"]) for body in (json.loads(rs[0]["body"]) for rs in by_id.values()))
    want = Counter((a.event_type, f"alert_{a.id}") for a in alerts)
    created = Counter(a.id for a in alerts if a.event_type == EventType.ALERT_CREATED)
    follow_ups = Counter(event for event, _ in kept if event != EventType.ALERT_CREATED)
    unrecorded = {m: len(by_id.get(m, [])) - attempts[m][0] for m in attempts}  # requests the database never logged
    by_mode = {mode: [m for m, md in hooks.mode.items() if md == mode] for mode in FLAKY_MODES}
    print(
        f"[faults] alerts to subscribed relatives {len(created)} "
        f"({dict(Counter(a.kind for a in alerts if a.event_type == EventType.ALERT_CREATED))}), follow-ups "
        f"{dict(follow_ups)}; "
        f"webhook requests received {len(received)}, distinct webhook-ids {len(by_id)}, redelivered ids "
        f"{len(redelivered)} (received {sorted(redelivered.values(), reverse=True)} times); undelivered {len(undelivered)}; "
        f"after dedup by webhook-id {sum(kept.values())} messages for {len(want)} (event, alert)"
    )
    print(
        "[faults] first attempts failed on purpose: "
        + "; ".join(f"{mode} {len(ids)}" for mode, ids in by_mode.items())
        + f"; worker SIGKILLed mid-POST at t={lives.hook_kills} s; "
        f"attempts logged (status, error) of those: "
        + "; ".join(
            f"{hooks.mode[m]}: {list(zip(attempts[m][1], [e and e.split(':')[0] for e in attempts[m][2]]))}"
            for m in hooks.mode
            if m in attempts
        )
        + f"; requests never logged as an attempt (sender killed) "
        f"{sum(v for v in unrecorded.values() if v > 0)}; requests cut off mid-body (not deliveries) "
        f"{sum(rec.incomplete for rec in site.receivers)}"
    )
    dash = site.dashboard_figures(records)
    print(f"[faults] dashboards (errors while the API was killed or PostgreSQL restarting): {dash}")
    assert alerts, "no alert raised: the fall boards should have fallen"
    assert not undelivered, undelivered[:5]
    assert verified and same_body
    assert redelivered, "no webhook-id arrived twice: dedup untested"
    assert all(len(by_id[m]) >= 2 for m in hooks.mode), {m: len(by_id[m]) for m in hooks.mode}
    assert kept == want and set(kept.values()) == {1}, (kept, want)
    assert set(created.values()) == {1} and len(created) == len({a.id for a in alerts}), created
    assert len(by_id) == len({a.message_id for a in alerts}) == len(alerts)
    assert by_mode["kill-worker"] and lives.hook_kills and all(unrecorded[m] >= 1 for m in by_mode["kill-worker"])
    with httpx.Client(
        base_url=f"http://127.0.0.1:{site.api_port}", timeout=10, headers={"authorization": f"Bearer {site.token}"}
    ) as client:  # recovered: the API answers again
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
    from carewatch.store import migrate

    url = f"sqlite:///{tmp_path / 'carewatch.sqlite'}"
    migrate.upgrade(url)
    db = Database(url)
    n_boards, per_batch_s, fs = 50, 2.0, 162.0
    radios = [0x5100 + b for b in range(n_boards)]
    with db.write() as s:
        ids = {
            r: devices_repo.register_device(s, serial_number=f"SQ-{r:x}", radio_id=r, separation_m=0.1).id
            for r in radios
        }
        _, key = ingest_repo.create_api_key(s, b"reliability-pepper", label="gw")
    db.dispose()
    t_base = datetime.now(UTC).replace(microsecond=0) - timedelta(hours=3)
    n_per = int(per_batch_s * fs)

    def counts(r, k):  # deterministic samples of batch k of board r
        i = np.arange(k * n_per, (k + 1) * n_per)[:, None]
        return (512 + (i * (np.arange(6) + 1) * 7 + r * 13) % 301 - 150).astype(np.int16)

    def body(k):
        return batch.encode_binary(
            [batch.Block(r, k * n_per, t_base + timedelta(seconds=k * per_batch_s), counts(r, k)) for r in radios]
        )

    port = free_port()
    env = {
        "DATABASE_URL": url,
        "CAREWATCH_SECRET_KEY": "reliability-pepper",
        "CAREWATCH_DATA_DIR": str(tmp_path / "data"),
        "CAREWATCH_MIGRATE_ON_START": "false",
    }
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
                    r = c.post(
                        f"http://127.0.0.1:{port}/api/v1/ingest",
                        content=body(k),
                        headers={"content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"},
                    )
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
                f = ingest_repo.load_frames(
                    s, ids[r], datetime(2000, 1, 1, tzinfo=UTC), datetime(2100, 1, 1, tzinfo=UTC)
                )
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
        api = procs.start(
            f"api{life}",
            [PY, "-m", "carewatch", "serve", "--port", str(port), "--workers", "2", "--log-level", "warning"],
            env=env,
        )
        wait_for(lambda: _ok(port), 90, "the API on SQLite")
        with lock:  # resend what the previous life never acknowledged
            resend, pending[:] = sorted(set(pending) - acked), []
        for k in resend:
            assert (
                httpx.post(
                    f"http://127.0.0.1:{port}/api/v1/ingest",
                    content=body(k),
                    timeout=30,
                    headers={"content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"},
                ).status_code
                == 200
            )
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
        figures.append(
            f"life {life}: killed after {dt:.1f} s, {len(snapshot) - before} batches acknowledged "
            f"({frames / dt:,.0f} frames/s), not acknowledged (resent next life) {len(set(pending) - snapshot)}, integrity_check {result}"
        )
        assert result == [("ok",)], result
    api = procs.start(
        "api-final",
        [PY, "-m", "carewatch", "serve", "--port", str(port), "--workers", "1", "--log-level", "warning"],
        env=env,
    )
    wait_for(lambda: _ok(port), 90, "the API on SQLite")
    for k in sorted(set(pending) - acked):
        assert (
            httpx.post(
                f"http://127.0.0.1:{port}/api/v1/ingest",
                content=body(k),
                timeout=30,
                headers={"content-type": batch.MEDIA_TYPE, "authorization": f"Bearer {key}"},
            ).status_code
            == 200
        )
        acked.add(k)
    procs.stop(api)
    got = check(acked)
    total = sum(len(f.seq) for f in got.values())
    print("\n[sqlite] " + "\n[sqlite] ".join(figures))
    print(
        f"[sqlite] final: {len(acked)} batches x {n_boards} boards x {n_per} frames; stored {total} frames, "
        f"each once; integrity_check {integrity()}"
    )
    assert total == len(acked) * n_per * n_boards
    assert integrity() == [("ok",)]


def _ok(port) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


# --- SQLite, gateways writing straight into the database ------------------------------------------

GW_BOARDS = 4
GW_SPEED = 50.0  # each board streams 50x real time: 8,100 frames/s, 4 boards = 200 boards' worth
GW_RECORDING_S = 3600.0  # 583,200 frames per board (the 16-bit sequence wraps eight times), ~72 s of streaming
# (at 100x, 36 s, a machine at load 6-9 restarted gateways so slowly that every board passed 80 % before the
# sixth kill: the kills need streaming time, not the machine's speed)
GW_KILLS = 6


def _journal_prefix(spool, checkpoint: dict) -> list[tuple[float, bytes]]:
    """The journal records before the checkpoint position (what the gateway has acknowledged)."""
    from carewatch.ingest.journal import RECORD

    segments = sorted(int(p.stem.split("-")[1]) for p in spool.glob("journal-*.log"))
    # 64 MB segments, ~8 MB per board here: nothing pruned, the whole history is in segment 1
    assert segments and segments[0] == 1, segments
    records = []
    for seg in range(1, checkpoint["segment"] + 1):
        blob = (spool / f"journal-{seg:08d}.log").read_bytes()
        end = checkpoint["offset"] if seg == checkpoint["segment"] else len(blob)
        off = 0
        while off < end:
            t, n = RECORD.unpack_from(blob, off)
            records.append((t, blob[off + RECORD.size : off + RECORD.size + n]))
            off += RECORD.size + n
        assert off == end, "the checkpoint is a record boundary"
    return records


@pytest.mark.timeout(480)
def test_sqlite_gateways_sigkill_during_heavy_ingest_nothing_acknowledged_missing(tmp_path, procs):
    """Real ``carewatch gateway --database sqlite:///…`` processes, one per board as in the demo, each fed by a
    real ``carewatch sim-device`` over its own pty (50x real time, seeded loss and corruption), all writing
    into one SQLite file.  Gateways are SIGKILLed at seeded random points of their stream while they ingest, then restarted
    on the same spool.

    *Acknowledged* (from ``ingest/gateway.py`` and ``journal.py``): the gateway saves its checkpoint — a
    journal position plus parser and sequence state, written to ``spool/checkpoint.json`` with fsync and an
    atomic rename — only after the sink's database transaction has committed; it is the gateway's statement
    that every frame in the journal before that position is stored.  (Frames the board wrote are not
    acknowledged by the gateway until then: bytes read but not checkpointed are replayed from the journal,
    bytes not read yet wait in the pty.)  After each kill, before the restart: ``PRAGMA integrity_check``
    is ``ok``; the journal up to the checkpoint, decoded with a fresh parser, is exactly the board's first
    intact frames, and all of them are in the database, each once, with their counts.  At the end (the
    gateways restarted, the frames committed after the last checkpoint resent and dropped as duplicates):
    every intact frame of every board stored exactly once, ``frames_stored`` counted once, no duplicate chunk.
    """
    from carewatch.ingest.radio import RadioParser
    from carewatch.sim import simulate
    from carewatch.store import migrate

    t_test = time.perf_counter()
    dbfile = tmp_path / "carewatch.sqlite"
    url = f"sqlite:///{dbfile}"
    migrate.upgrade(url)
    scenarios = ["mixed", "pacing", "fall", "random"]
    boards = [
        {"radio": 0x6100 + b, "scenario": scenarios[b % len(scenarios)], "seed": 40 + b} for b in range(GW_BOARDS)
    ]
    db = Database(url)
    with db.write() as s:
        for b in boards:
            sim = simulate(b["scenario"], seed=b["seed"], duration_s=GW_RECORDING_S)
            b["samples"] = sim.recording.samples.reshape(len(sim.recording.samples), -1)
            b["device"] = devices_repo.register_device(
                s,
                serial_number=f"GW-{b['radio']:x}",
                radio_id=b["radio"],
                n_sensors=2,
                separation_m=sim.recording.separation_m,
                sampling_hz=sim.recording.sampling_hz,
            ).id
    db.dispose()
    env = {"CAREWATCH_SECRET_KEY": "reliability-pepper", "CAREWATCH_DATA_DIR": str(tmp_path / "data")}

    def start_gateway(g):
        b = boards[g]
        b["gw"] = procs.start(
            f"gateway{g}",
            [
                PY,
                "-m",
                "carewatch",
                "gateway",
                "--serial",
                str(tmp_path / f"radio{g}"),
                "--database",
                url,
                "--spool",
                str(tmp_path / f"spool{g}"),
                "--flush-interval",
                "0.1",
            ],
            env=env,
        )
        b["life_base"] = stored_count(g)

    def stored_count(g):
        con = sqlite3.connect(dbfile, timeout=30)
        try:
            return con.execute("SELECT frames_stored FROM devices WHERE id = ?", (boards[g]["device"],)).fetchone()[0]
        finally:
            con.close()

    def integrity():
        con = sqlite3.connect(dbfile, timeout=30)
        try:
            return con.execute("PRAGMA integrity_check").fetchall()
        finally:
            con.close()

    def stored_frames(g):
        db = Database(url)
        try:
            with db.session() as s:
                return ingest_repo.load_frames(s, boards[g]["device"], *FAR)
        finally:
            db.dispose()

    def sample_index(seq):
        return seq - seq[0] + int(seq[0]) % 65536 if len(seq) else seq

    def check_stored(g, n_min: int) -> int:
        """The board's frames in the database: a prefix of its intact frames (at least ``n_min``), each once."""
        b = boards[g]
        f = stored_frames(g)
        assert np.all(np.diff(f.seq) > 0), f"board {b['radio']:#x}: a frame stored twice"
        n = len(f.seq)
        assert n >= n_min, (
            f"board {b['radio']:#x}: {n_min - n} acknowledged frames missing (stored {n}, acknowledged {n_min})"
        )
        assert np.array_equal(sample_index(f.seq), b["intact"][:n]), (
            f"board {b['radio']:#x}: stored frames are not the intact ones"
        )
        assert np.array_equal(f.counts, b["samples"][b["intact"][:n]]), f"board {b['radio']:#x}: counts differ"
        return n

    def journal_quiet(g, quiet_s: float = 0.1) -> None:
        """Until the gateway's journal has not grown for ``quiet_s``: it has read what its pty held."""
        journal = tmp_path / f"spool{g}" / "journal-00000001.log"
        size, since = -1, time.monotonic()
        while time.monotonic() - since < quiet_s:
            now = journal.stat().st_size
            if now != size:
                size, since = now, time.monotonic()
            time.sleep(0.005)

    def acknowledged(g) -> int:
        """Frames of the journal before the checkpoint, checked to be the board's first intact frames."""
        b, spool = boards[g], tmp_path / f"spool{g}"
        path = spool / "checkpoint.json"
        if not path.exists():
            return 0
        records = _journal_prefix(spool, json.loads(path.read_text()))
        frames = RadioParser().feed_records(records)
        n = len(frames)
        assert np.all(frames.radio_id == b["radio"])
        assert np.array_equal(frames.seq16, b["intact"][:n] % 65536), f"board {b['radio']:#x}: journal != intact frames"
        assert np.array_equal(frames.counts, b["samples"][b["intact"][:n]])
        return n

    for g, b in enumerate(boards):
        b["dev"] = procs.start(
            f"board{g}",
            [
                PY,
                "-m",
                "carewatch",
                "sim-device",
                "--serial",
                f"pty:{tmp_path / f'radio{g}'}",
                "--scenario",
                b["scenario"],
                "--seed",
                str(b["seed"]),
                "--duration",
                str(GW_RECORDING_S),
                "--radio-id",
                str(b["radio"]),
                "--speed",
                str(GW_SPEED),
                "--loss-rate",
                "0.005",
                "--corrupt-rate",
                "0.005",
                "--report",
                str(tmp_path / f"sent{g}.json"),
                "--linger",
                "600",
            ],
            env=env,
        )
    for g, b in enumerate(boards):  # the report (frames sent intact) is written before the first frame
        wait_for(lambda: (tmp_path / f"sent{g}.json").exists() and (tmp_path / f"radio{g}").exists(), 60, f"board {g}")
        b["intact"] = np.array(json.loads((tmp_path / f"sent{g}.json").read_text())["intact"])
        start_gateway(g)
    t0 = time.time()
    wait_for(lambda: all(stored_count(g) > 0 for g in range(GW_BOARDS)), 60, "every gateway storing")
    rng = np.random.default_rng(SEED)
    # Kills are placed by progress, not by wall time: on a loaded machine restarts take seconds, and a kill planned
    # for second 15 could find its board done.  A board blocks while its gateway is down and then catches up at
    # full speed (it paces by the clock), so the board restarted last is chosen only when no other is below 80 %.
    # A kill that still finds its board done (everything stored) is checked like any other but not counted.
    # The board is paused (SIGSTOP) until its gateway has journaled what the pty holds, and the gateway is killed
    # then: a kill between the reader's read() and its journal write() loses that one read (docs/protocol.md),
    # the window this test does not aim at; its forwarder is still anywhere in its commit cycle.  (Pausing the
    # other boards too would not help: each would catch up at full speed when it goes on.)
    progress_at_kill = np.sort(rng.uniform(0.08, 0.7, GW_KILLS))
    figures, missed, resent, last = [], [], 0, None
    while len(figures) < GW_KILLS:
        share = progress_at_kill[len(figures)]
        streaming = [g for g, b in enumerate(boards) if stored_count(g) < 0.8 * len(b["intact"])]
        assert streaming, f"every board passed 80 % before kill {len(figures) + 1} of {GW_KILLS}: " + "; ".join(
            figures + missed
        )
        calm = [g for g in streaming if g != last] or streaming
        g = calm[int(rng.integers(0, len(calm)))]
        b = boards[g]
        # this life is ingesting (it has committed frames since its start) and has reached its share
        wait_for(
            lambda: stored_count(g) > max(b["life_base"], share * len(b["intact"]) - 1),
            60,
            f"gateway {g} storing {share:.0%} of its frames",
        )
        time.sleep(rng.uniform(0.0, 0.25))  # anywhere in the 0.1 s commit cycle
        os.killpg(b["dev"].pid, signal.SIGSTOP)
        journal_quiet(g)
        t_kill = time.time() - t0
        procs.kill_group(b["gw"])
        result = integrity()
        acked = acknowledged(g)
        stored = check_stored(g, acked)
        assert result == [("ok",)], result
        outcome = (
            f"t={t_kill:.1f} s gateway{g}: {stored:,} of {len(b['intact']):,} frames stored, "
            f"{acked:,} acknowledged (checkpoint), {stored - acked:,} committed after it (resent), "
            f"integrity_check {result[0][0]}"
        )
        if stored < len(b["intact"]):
            resent += stored - acked
            figures.append(outcome)
        else:
            missed.append(f"{outcome} (board done before the kill: not counted)")
            assert len(missed) <= GW_KILLS, "\n".join(missed)
        time.sleep(rng.uniform(0.2, 1.0))
        start_gateway(g)
        os.killpg(b["dev"].pid, signal.SIGCONT)
        last = g
    t_kills = time.time() - t0
    total = sum(len(b["intact"]) for b in boards)
    wait_for(
        lambda: all(stored_count(g) >= len(b["intact"]) for g, b in enumerate(boards)),
        150,
        "every intact frame stored",
        0.5,
    )
    t_done = time.time() - t0
    dup_final = 0
    for g, b in enumerate(boards):
        assert procs.stop(b["gw"], 30) == 0, procs.tail(f"gateway{g}")
        stats = [json.loads(line) for line in procs.tail(f"gateway{g}", 4000).splitlines() if line.startswith("{")]
        dup_final += stats[-1]["duplicate"]
    for g, b in enumerate(boards):
        assert check_stored(g, len(b["intact"])) == len(b["intact"])
        assert stored_count(g) == len(b["intact"]), "frames_stored counted a frame twice"
    dup_chunks = (
        sqlite3.connect(dbfile)
        .execute(
            "SELECT count(*) FROM (SELECT device_id, start_seq FROM frame_chunks GROUP BY 1, 2 HAVING count(*) > 1)"
        )
        .fetchone()[0]
    )
    final = integrity()
    generated = sum(len(b["samples"]) for b in boards)
    print("\n[sqlite-gateway] " + "\n[sqlite-gateway] ".join(figures + missed))
    print(
        f"[sqlite-gateway] {GW_BOARDS} boards x {GW_SPEED:.0f} real time, {GW_KILLS} kills in {t_kills:.1f} s; frames "
        f"generated {generated:,}, intact {total:,}, stored {total:,} each once ({total / t_done:,.0f} frames/s over "
        f"{t_done:.1f} s incl. kills); committed but not acknowledged at a kill, resent and dropped as duplicates "
        f"{resent:,} (duplicates dropped in the final lives {dup_final:,}); duplicate chunks {dup_chunks}; "
        f"integrity_check {final[0][0]}; test {time.perf_counter() - t_test:.1f} s"
    )
    assert dup_chunks == 0 and final == [("ok",)]
    assert len(figures) == GW_KILLS
