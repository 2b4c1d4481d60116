"""Shared fixtures and helpers of the REST API tests (imported by the ``test_api_*`` modules).

A real database (SQLite file or the PostgreSQL server, from ``database_url``),
the real app in-process (Starlette's TestClient runs its lifespan: migrations,
engine), real Argon2 hashing.
"""

from __future__ import annotations

import secrets
import socket
import time
from datetime import datetime, timedelta, timezone

import httpx

import numpy as np
import pytest
from fastapi.testclient import TestClient

from carewatch.api.app import create_app
from carewatch.api.auth import service
from carewatch.bench.api import seed_week
from carewatch.store import accounts, queries
from carewatch.store.db import Database
from carewatch.store.models import utcnow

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


_HASHES: dict[str, str] = {}


def make_user(db: Database, username: str, role: str, password: str = PASSWORD) -> int:
    """A user with a real Argon2 hash (computed once per password: hashing dominates the suite's time)."""
    if password not in _HASHES:
        _HASHES[password] = service.hash_password(password)
    with db.write() as s:
        return accounts.create_user(s, username, _HASHES[password], role).id


def token_for(client: TestClient, username: str, password: str = PASSWORD) -> dict:
    """A bearer token through the real ``/auth/token``."""
    r = client.post("/api/v1/auth/token", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def session_for(db: Database, user_id: int) -> dict:
    """A bearer session created in the store directly (what a login stores), without the Argon2 check."""
    token = f"{service.TOKEN_PREFIX}_{secrets.token_urlsafe(32)}"
    with db.write() as s:
        accounts.create_session(s, user_id, service.token_hash(token), "bearer", utcnow() + timedelta(hours=1))
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def world(client, db):
    """Two patients with a day and a half of results; admin, nurse and one relative per patient."""
    end = datetime.now(timezone.utc)
    p1, p2 = seed_week(db, patients=2, days=1, end=end)
    ids, headers = staff_and_relatives(db, p1, p2)
    return {"p1": p1, "p2": p2, "users": ids, "h": headers, "end": end}


def staff_and_relatives(db: Database, p1: int, p2: int) -> tuple[dict[str, int], dict[str, dict[str, str]]]:
    """Users admin, nurse, rel1 (linked to ``p1``) and rel2 (``p2``): their ids and bearer headers."""
    ids = {name: make_user(db, name, role) for name, role in
           (("admin", "admin"), ("nurse", "nurse"), ("rel1", "relative"), ("rel2", "relative"))}
    with db.write() as s:
        accounts.link_relative(s, p1, ids["rel1"], "daughter")
        accounts.link_relative(s, p2, ids["rel2"], "son")
    return ids, {name: session_for(db, uid) for name, uid in ids.items()}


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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until_serving(base: str, proc=None, timeout_s: float = 60.0) -> None:
    """Until ``base``/healthz answers 200; fails if ``proc`` (the server process) exits first."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if httpx.get(f"{base}/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline and (proc is None or proc.poll() is None), f"{base} did not start"
        time.sleep(0.1)
