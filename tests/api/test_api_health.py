"""/healthz, /readyz (database, migrations, worker heartbeat) and /metrics (Prometheus text)."""

from __future__ import annotations

import hashlib
import socket
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from carewatch.api.app import create_app
from carewatch.devices import repository as devices_repo
from carewatch.store import migrate
from carewatch.store.models import utcnow
from carewatch.windows import repository as windows_repo
from carewatch.worker import repository as worker_repo
from tests.support.api import ingest_counts, make_user, token_for


def _beat(db, at):
    with db.write() as s:
        worker_repo.heartbeat(s, "w1", hostname=socket.gethostname(), pid=1, started_at=at, counters={}, now=at)


def test_healthz_and_readyz(client, db):
    assert client.get("/healthz").json() == {"status": "ok"}
    make_user(db, "ops", "admin")
    admin = token_for(client, "ops")
    r = client.get("/readyz", headers=admin)
    assert r.status_code == 503
    checks = r.json()["checks"]
    assert checks["database"]["ok"] and checks["migrations"]["ok"] and not checks["worker"]["ok"]
    assert client.get("/readyz").json() == {"status": "unavailable"}  # anonymous: up or down, nothing more
    _beat(db, utcnow() - timedelta(minutes=5))
    assert client.get("/readyz").status_code == 503
    _beat(db, utcnow())
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json() == {"status": "ready"}
    assert client.get("/readyz", headers=admin).json()["checks"]["worker"]["ok"]


def test_readyz_sees_missing_migrations(api_env, db):
    if not api_env.startswith("sqlite"):
        return  # one backend is enough to check the comparison; PostgreSQL is shared by the session
    _beat(db, utcnow())
    make_user(db, "ops", "admin")
    with TestClient(create_app()) as c:
        admin = token_for(c, "ops")
        migrate.downgrade(api_env, "0003")  # the accounts (and so the admin's session) stay
        r = c.get("/readyz", headers=admin)
        head = ScriptDirectory.from_config(migrate.alembic_config(api_env)).get_current_head()
        assert r.status_code == 503 and r.json()["checks"]["migrations"] == {
            "ok": False,
            "current": "0003",
            "head": head,
        }
        migrate.upgrade(api_env)


def test_metrics(client, db):
    make_user(db, "mo", "admin")
    h = token_for(client, "mo")
    client.get("/api/v1/patients", headers=h)
    with db.write() as s:
        dev = devices_repo.register_device(s, serial_number="M-1", radio_id=5)
    ingest_counts(db, dev.id, np.full((1620, 6), 512, np.int16), datetime.now(UTC) - timedelta(seconds=20))
    with db.write() as s:
        windows_repo.plan_windows(s, window_s=600, context_s=5, grace_s=5, reopen_delay_s=0, now=utcnow())
    r = client.get("/metrics", headers=h)
    assert r.headers["content-type"].startswith("text/plain")
    fam = {f.name: f for f in text_string_to_metric_families(r.text)}
    assert fam["carewatch_ingest_frames_per_second"].samples[0].value == 1620 / 60
    assert fam["carewatch_window_backlog"].samples[0].value >= 1
    assert "carewatch_alerts" in fam and "carewatch_webhook_failures" in fam
    lat = [
        s
        for s in fam["carewatch_http_request_duration_seconds"].samples
        if s.name.endswith("_count") and s.labels["route"] == "/api/v1/patients"
    ]
    assert lat and lat[0].value >= 1 and lat[0].labels["status"] == "200"


def test_metrics_needs_an_admin_or_the_scrape_token(api_env, db, monkeypatch):
    token = "cwm_scrape-token-for-the-test"
    monkeypatch.setenv("CAREWATCH_API_METRICS_TOKEN_SHA256", hashlib.sha256(token.encode()).hexdigest())
    make_user(db, "nina", "nurse")
    with TestClient(create_app()) as c:
        assert c.get("/metrics").status_code == 401
        assert c.get("/metrics", headers={"Authorization": "Bearer cwm_wrong"}).status_code == 401
        assert c.get("/metrics", headers=token_for(c, "nina")).status_code == 403
        r = c.get("/metrics", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 200 and "carewatch_window_backlog" in r.text


def test_metrics_token_command_prints_a_matching_hash(capsys):
    from carewatch.cli import main

    assert main(["metrics-token"]) == 0
    out = capsys.readouterr().out
    token = out.split("shown once): ", 1)[1].split()[0]
    assert f"CAREWATCH_API_METRICS_TOKEN_SHA256={hashlib.sha256(token.encode()).hexdigest()}" in out


@pytest.mark.slow
def test_latency_histogram_covers_every_worker_process(tmp_path):
    """``serve --workers 2``: each scrape reports the requests of both processes, not of the one that answered."""
    import os
    import subprocess
    import sys
    import time

    import httpx

    from carewatch.accounts import service
    from carewatch.accounts.settings import AuthSettings
    from carewatch.store.db import Database

    url = f"sqlite:///{tmp_path / 'm.sqlite'}"
    migrate.upgrade(url)
    db = Database(url)
    with db.write() as s:
        service.new_user(s, "root", "a-long-password-1", "admin", AuthSettings())
    db.dispose()
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {
        **os.environ,
        "DATABASE_URL": url,
        "CAREWATCH_DATA_DIR": str(tmp_path),
        "CAREWATCH_SECRET_KEY": "m",
        "CAREWATCH_API_CACHE_TTL_S": "0",
    }
    prom = tmp_path / "prometheus"
    prom.mkdir()
    env["PROMETHEUS_MULTIPROC_DIR"] = str(prom)  # as a deployment would set it; serve sets one by itself otherwise
    proc = subprocess.Popen(
        [sys.executable, "-m", "carewatch", "serve", "--port", str(port), "--workers", "2", "--log-level", "warning"],
        env=env,
    )
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(f"{base}/healthz", timeout=1)
                break
            except httpx.HTTPError:
                assert time.monotonic() < deadline, "the API did not start"
                time.sleep(0.2)
        token = httpx.post(
            f"{base}/api/v1/auth/token", json={"username": "root", "password": "a-long-password-1"}
        ).json()["access_token"]
        h = {"Authorization": f"Bearer {token}"}
        n = 60
        for _ in range(n):  # fresh connections: spread over both processes
            assert httpx.get(f"{base}/api/v1/auth/me", headers=h).status_code == 200
        assert len(list(prom.glob("histogram_*.db"))) == 2  # both processes answered some
        for _ in range(4):  # whichever process answers, it counts all n
            fam = {f.name: f for f in text_string_to_metric_families(httpx.get(f"{base}/metrics", headers=h).text)}
            count = sum(
                s.value
                for s in fam["carewatch_http_request_duration_seconds"].samples
                if s.name.endswith("_count") and s.labels["route"] == "/api/v1/auth/me"
            )
            assert count == n
    finally:
        proc.terminate()
        proc.wait(20)


def test_database_unreachable_gives_503_with_retry_after(monkeypatch):
    """A database that refuses connections (down, restarting): 503 problem + Retry-After, never 500 or 401."""
    from carewatch.ingest.repository import API_KEY_PREFIX

    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    monkeypatch.setenv("DATABASE_URL", f"postgresql+psycopg://postgres@127.0.0.1:{port}/carewatch")
    monkeypatch.setenv("CAREWATCH_MIGRATE_ON_START", "false")
    monkeypatch.setenv("CAREWATCH_SECRET_KEY", "test")
    with TestClient(create_app(), raise_server_exceptions=False) as c:
        assert c.get("/healthz").status_code == 200
        assert c.get("/readyz").status_code == 503
        for r in (
            c.get("/api/v1/patients", headers={"authorization": "Bearer some-session-token"}),
            c.post(
                "/api/v1/ingest",
                content=b"\x00" * 16,
                headers={
                    "authorization": f"Bearer {API_KEY_PREFIX}_abcdef_secret",
                    "content-type": "application/vnd.carewatch.frames",
                },
            ),
        ):
            assert r.status_code == 503 and r.headers["retry-after"] == "2", r.text
            assert r.headers["content-type"].startswith("application/problem+json")
            assert "database is unavailable" in r.json()["detail"]


def test_only_an_unreachable_or_busy_database_counts_as_unavailable():
    import sqlite3

    import psycopg
    from sqlalchemy.exc import OperationalError, ProgrammingError
    from sqlalchemy.exc import TimeoutError as PoolTimeout

    from carewatch.api.problems import database_unavailable

    def wrap(cls, orig):
        return cls("SELECT 1", {}, orig)

    assert database_unavailable(wrap(OperationalError, sqlite3.OperationalError("database is locked")))
    assert not database_unavailable(wrap(OperationalError, sqlite3.OperationalError("no such table: patients")))
    assert database_unavailable(wrap(OperationalError, psycopg.OperationalError("connection refused")))
    assert database_unavailable(wrap(OperationalError, psycopg.errors.LockNotAvailable("lock timeout")))
    assert database_unavailable(wrap(OperationalError, psycopg.errors.AdminShutdown("terminating connection")))
    assert not database_unavailable(wrap(ProgrammingError, psycopg.errors.UndefinedTable("no table")))
    assert database_unavailable(PoolTimeout("QueuePool limit reached"))
    assert not database_unavailable(ValueError("not a database error"))
