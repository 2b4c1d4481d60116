"""Helpers of the REST API tests: users, tokens, problems, free ports (fixtures: ``tests.support.fixtures``).

A real database (SQLite file or the PostgreSQL server, from ``database_url``),
the real app in-process (Starlette's TestClient runs its lifespan: migrations,
engine), real Argon2 hashing.
"""

from __future__ import annotations

import secrets
import time
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np
from fastapi.testclient import TestClient

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts import service
from carewatch.accounts.settings import AuthSettings
from carewatch.ingest import repository as ingest_repo
from carewatch.patients import repository as patients_repo
from carewatch.store.db import Database
from carewatch.store.models import utcnow

PASSWORD = "correct horse battery"
PROBLEM = "application/problem+json"


_HASHES: dict[str, str] = {}


def make_user(db: Database, username: str, role: str, password: str = PASSWORD) -> int:
    """A user with a real Argon2 hash, at the suite's cost (``tests/conftest.py``), computed once per password."""
    if password not in _HASHES:
        _HASHES[password] = service.hash_password(password, AuthSettings())
    with db.write() as s:
        return accounts_repo.create_user(s, username, _HASHES[password], role).id


def token_for(client: TestClient, username: str, password: str = PASSWORD) -> dict:
    """A bearer token through the real ``/auth/token``."""
    r = client.post("/api/v1/auth/token", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['access_token']}"}


def session_for(db: Database, user_id: int) -> dict:
    """A bearer session created in the store directly (what a login stores), without the Argon2 check."""
    token = f"{service.TOKEN_PREFIX}_{secrets.token_urlsafe(32)}"
    with db.write() as s:
        accounts_repo.create_session(s, user_id, service.token_hash(token), "bearer", utcnow() + timedelta(hours=1))
    return {"Authorization": f"Bearer {token}"}


def staff_and_relatives(db: Database, p1: int, p2: int) -> tuple[dict[str, int], dict[str, dict[str, str]]]:
    """Users admin, nurse, rel1 (linked to ``p1``) and rel2 (``p2``): their ids and bearer headers."""
    ids = {
        name: make_user(db, name, role)
        for name, role in (("admin", "admin"), ("nurse", "nurse"), ("rel1", "relative"), ("rel2", "relative"))
    }
    with db.write() as s:
        patients_repo.link_relative(s, p1, ids["rel1"], "daughter")
        patients_repo.link_relative(s, p2, ids["rel2"], "son")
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
        ingest_repo.ingest_runs(
            s, {device_id: [ingest_repo.FrameRun(start_seq, start_at, counts.reshape(len(counts), -1))]}
        )


def recent(minutes: float) -> datetime:
    return datetime.now(UTC) - timedelta(minutes=minutes)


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
