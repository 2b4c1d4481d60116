"""Shared fixtures and helpers of the REST API tests (imported by the ``test_api_*`` modules).

A real database (SQLite file or the PostgreSQL server, from ``database_url``),
the real app in-process (Starlette's TestClient runs its lifespan: migrations,
engine), real Argon2 hashing.
"""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from fastapi.testclient import TestClient

from carewatch.api.app import create_app
from carewatch.api.auth import service
from carewatch.api.auth.settings import AuthSettings
from carewatch.bench.api import seed_week
from carewatch.store import accounts, queries
from carewatch.store.db import Database

PASSWORD = "correct horse battery"
PROBLEM = "application/problem+json"


@pytest.fixture
def api_env(env_database, monkeypatch):
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")
    monkeypatch.setenv("CAREWATCH_API_CACHE_TTL_S", "0")  # tests write behind the API's back; test_api_cache
    return env_database


@pytest.fixture
def db(api_env):
    database = Database(api_env)
    yield database
    database.dispose()


@pytest.fixture
def client(api_env):
    with TestClient(create_app(), base_url="http://testserver") as c:
        yield c


def make_user(db: Database, username: str, role: str, password: str = PASSWORD) -> int:
    with db.write() as s:
        return service.new_user(s, username, password, role, AuthSettings()).id


def token_for(client: TestClient, username: str, password: str = PASSWORD) -> dict:
    r = client.post("/api/v1/auth/token", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


@pytest.fixture
def world(client, db):
    """Two patients with a day and a half of results; admin, nurse and one relative per patient."""
    end = datetime.now(timezone.utc)
    p1, p2 = seed_week(db, patients=2, days=1, end=end)
    ids = {name: make_user(db, name, role) for name, role in
           (("admin", "admin"), ("nurse", "nurse"), ("rel1", "relative"), ("rel2", "relative"))}
    with db.write() as s:
        accounts.link_relative(s, p1, ids["rel1"], "daughter")
        accounts.link_relative(s, p2, ids["rel2"], "son")
    headers = {name: token_for(client, name) for name in ids}
    return {"p1": p1, "p2": p2, "users": ids, "h": headers, "end": end}


def assert_problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["title"] and body["type"]
    return body


def ingest_counts(db: Database, device_id: int, counts: np.ndarray, start_at: datetime, start_seq: int = 0) -> None:
    """Store frames (n, channels) of a board as the ingest path does."""
    with db.write() as s:
        queries.ingest_runs(s, {device_id: [queries.FrameRun(start_seq, start_at, counts.reshape(len(counts), -1))]})


def recent(minutes: float) -> datetime:
    return datetime.now(timezone.utc) - timedelta(minutes=minutes)
