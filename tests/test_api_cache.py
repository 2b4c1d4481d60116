"""The micro-cache of polling GETs: shared per audience (staff role / relative), short-lived,
stale-while-revalidate, emptied by writes, never serving an unknown or revoked credential."""
# ruff: noqa: F811  (fixtures imported from test_api_support)

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from carewatch.api.app import create_app
from carewatch.store import accounts, queries
from carewatch.store.account_models import UserSession
from sqlalchemy import select

from carewatch.store.models import Patient, utcnow
from test_api_support import api_env, db, make_user, token_for  # noqa: F401

TTL = 0.4


@pytest.fixture
def cached(api_env, db, monkeypatch):
    if not api_env.startswith("sqlite"):
        pytest.skip("the cache sits above the database; one backend is enough")
    monkeypatch.setenv("CAREWATCH_API_CACHE_TTL_S", str(TTL))
    with db.write() as s:
        p = queries.create_patient(s, "Alice")
    rel = make_user(db, "rel", "relative")
    make_user(db, "nurse", "nurse")
    make_user(db, "nurse2", "nurse")
    with db.write() as s:
        accounts.link_relative(s, p.id, rel)
    with TestClient(create_app()) as c:
        yield c, token_for(c, "nurse"), token_for(c, "rel")


def test_nurses_share_answers_relatives_and_strangers_do_not(cached, db):
    c, nurse, rel = cached
    other_nurse = token_for(c, "nurse2")
    assert names(c, nurse) == (200, ["Alice"])
    with db.write() as s:
        queries.create_patient(s, "Bob")
    assert names(c, other_nurse) == (200, ["Alice"])   # another nurse's session: the same audience, served cached
    assert names(c, rel) == (200, ["Alice"])           # the relative's own computation (Bob is not theirs)
    assert names(c, {"Authorization": "Bearer cws_not-a-session"})[0] == 401
    assert names(c, {"Cookie": "carewatch_session=forged"})[0] == 401
    assert names(c, {})[0] == 401


def test_ingest_does_not_empty_the_cache(cached, db):
    c, nurse, _ = cached
    names(c, nurse)
    with db.write() as s:
        queries.create_patient(s, "Bob")
    c.post("/api/v1/ingest", content=b"x")  # refused (no key), and it is only frames anyway
    assert names(c, nurse) == (200, ["Alice"])


def names(c, h):
    r = c.get("/api/v1/patients", headers=h)
    return r.status_code, [p["display_name"] for p in r.json()] if r.status_code == 200 else None


def test_cache_is_short_lived_and_revalidates(cached, db):
    c, nurse, rel = cached
    assert names(c, nurse) == (200, ["Alice"])
    with db.write() as s:
        queries.create_patient(s, "Bob")
    assert names(c, nurse) == (200, ["Alice"])          # fresh cached answer
    assert names(c, rel) == (200, ["Alice"])            # the relative's own answer, not the nurse's
    time.sleep(TTL * 1.5)
    assert names(c, nurse) == (200, ["Alice"])          # stale, served while one refresh runs
    time.sleep(0.1)
    assert names(c, nurse) == (200, ["Alice", "Bob"])   # refreshed
    time.sleep(TTL * 4)
    with db.write() as s:
        queries.create_patient(s, "Cyd")
    assert names(c, nurse) == (200, ["Alice", "Bob", "Cyd"])  # too old to serve stale: computed


def test_only_successful_authenticated_writes_empty_the_cache(cached, db):
    """Nobody can empty the cache at will: anonymous, refused and failed requests leave it alone."""
    c, nurse, _ = cached
    names(c, nurse)
    with db.write() as s:
        queries.create_patient(s, "Bob")
        alice = s.scalar(select(Patient.id).where(Patient.display_name == "Alice"))
    assert c.options("/api/v1/patients").status_code == 204  # anonymous OPTIONS
    assert c.post("/api/v1/auth/token", json={"username": "nurse", "password": "wrong"}).status_code == 401
    assert c.post("/api/v1/auth/password", headers=nurse,
                  json={"current_password": "x", "new_password": "y"}).status_code >= 400  # a failed write
    assert names(c, nurse) == (200, ["Alice"])
    r = c.post(f"/api/v1/patients/{alice}/snoozes", headers=nurse, json={"kind": "inactivity", "minutes": 5})
    assert r.status_code == 201
    assert names(c, nurse) == (200, ["Alice", "Bob"])


def test_revoked_session_is_not_served_for_long(cached, db):
    c, nurse, _ = cached
    assert names(c, nurse)[0] == 200
    with db.write() as s:  # as another worker process would: logout elsewhere
        s.query(UserSession).update({UserSession.revoked_at: utcnow()})
    time.sleep(TTL * 1.5)
    names(c, nurse)  # at most one stale answer while the refresh finds the session gone
    time.sleep(0.1)
    assert names(c, nurse)[0] == 401
