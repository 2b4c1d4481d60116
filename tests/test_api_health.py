"""/healthz, /readyz (database, migrations, worker heartbeat) and /metrics (Prometheus text)."""
# ruff: noqa: F811  (fixtures imported from test_api_support)

from __future__ import annotations

import socket
from datetime import datetime, timedelta, timezone

import numpy as np
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from carewatch.api.app import create_app
from carewatch.store import analysis, migrate, queries
from carewatch.store.models import utcnow
from test_api_support import api_env, client, db, ingest_counts, make_user, token_for  # noqa: F401


def _beat(db, at):
    with db.write() as s:
        analysis.heartbeat(s, "w1", hostname=socket.gethostname(), pid=1, started_at=at, counters={}, now=at)


def test_healthz_and_readyz(client, db):
    assert client.get("/healthz").json() == {"status": "ok"}
    r = client.get("/readyz")
    assert r.status_code == 503
    checks = r.json()["checks"]
    assert checks["database"]["ok"] and checks["migrations"]["ok"] and not checks["worker"]["ok"]
    _beat(db, utcnow() - timedelta(minutes=5))
    assert client.get("/readyz").status_code == 503
    _beat(db, utcnow())
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["status"] == "ready"


def test_readyz_sees_missing_migrations(api_env, db):
    if not api_env.startswith("sqlite"):
        return  # one backend is enough to check the comparison; PostgreSQL is shared by the session
    _beat(db, utcnow())
    with TestClient(create_app()) as c:
        migrate.downgrade(api_env, "0002")
        r = c.get("/readyz")
        head = ScriptDirectory.from_config(migrate.alembic_config(api_env)).get_current_head()
        assert r.status_code == 503 and r.json()["checks"]["migrations"] == {"ok": False, "current": "0002",
                                                                             "head": head}
        migrate.upgrade(api_env)


def test_metrics(client, db):
    make_user(db, "mo", "nurse")
    h = token_for(client, "mo")
    client.get("/api/v1/patients", headers=h)
    with db.write() as s:
        dev = queries.register_device(s, serial_number="M-1", radio_id=5)
    ingest_counts(db, dev.id, np.full((1620, 6), 512, np.int16), datetime.now(timezone.utc) - timedelta(seconds=20))
    with db.write() as s:
        analysis.plan_windows(s, window_s=600, context_s=5, grace_s=5, reopen_delay_s=0, now=utcnow())
    r = client.get("/metrics")
    assert r.headers["content-type"].startswith("text/plain")
    fam = {f.name: f for f in text_string_to_metric_families(r.text)}
    assert fam["carewatch_ingest_frames_per_second"].samples[0].value == 1620 / 60
    assert fam["carewatch_window_backlog"].samples[0].value >= 1
    assert "carewatch_alerts" in fam and "carewatch_webhook_failures" in fam
    lat = [s for s in fam["carewatch_http_request_duration_seconds"].samples
           if s.name.endswith("_count") and s.labels["route"] == "/api/v1/patients"]
    assert lat and lat[0].value >= 1 and lat[0].labels["status"] == "200"
