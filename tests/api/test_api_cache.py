"""The micro-cache of polling GETs: shared per audience (staff role / relative), short-lived,
stale-while-revalidate, emptied by writes, never serving an unknown or revoked credential."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from carewatch.accounts.models import UserSession
from carewatch.api import cache
from carewatch.api.app import create_app
from carewatch.patients import repository as patients_repo
from carewatch.patients.models import Patient
from carewatch.store.models import utcnow
from tests.support import factories
from tests.support.api import make_user, token_for

TTL = 0.4


class FakeClock:
    """The cache's clock: time passes only when a test says so, however slow the machine is."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(cache, "clock", fake)
    return fake


def eventually(check, timeout_s: float = 30.0):
    """``check()`` until it is true: a background refresh finishes when the machine lets it."""
    deadline = time.monotonic() + timeout_s
    while not (result := check()):
        assert time.monotonic() < deadline, "not true in time"
        time.sleep(0.02)
    return result


@pytest.fixture
def cached(api_env, db, monkeypatch, clock):
    if not api_env.startswith("sqlite"):
        pytest.skip("the cache sits above the database; one backend is enough")
    monkeypatch.setenv("CAREWATCH_API_CACHE_TTL_S", str(TTL))
    alice = factories.patient(db, "Alice")
    rel = make_user(db, "rel", "relative")
    make_user(db, "nurse", "nurse")
    make_user(db, "nurse2", "nurse")
    with db.write() as s:
        patients_repo.link_relative(s, alice, rel)
    with TestClient(create_app()) as c:
        yield c, token_for(c, "nurse"), token_for(c, "rel")


def test_nurses_share_answers_relatives_and_strangers_do_not(cached, db):
    c, nurse, rel = cached
    other_nurse = token_for(c, "nurse2")
    assert names(c, nurse) == (200, ["Alice"])
    factories.patient(db, "Bob")
    assert names(c, other_nurse) == (200, ["Alice"])  # another nurse's session: the same audience, served cached
    assert names(c, rel) == (200, ["Alice"])  # the relative's own computation (Bob is not theirs)
    assert names(c, {"Authorization": "Bearer cws_not-a-session"})[0] == 401
    assert names(c, {"Cookie": "carewatch_session=forged"})[0] == 401
    assert names(c, {})[0] == 401


def test_ingest_does_not_empty_the_cache(cached, db):
    c, nurse, _ = cached
    names(c, nurse)
    factories.patient(db, "Bob")
    c.post("/api/v1/ingest", content=b"x")  # refused (no key), and it is only frames anyway
    assert names(c, nurse) == (200, ["Alice"])


def names(c, h):
    r = c.get("/api/v1/patients", headers=h)
    return r.status_code, [p["display_name"] for p in r.json()] if r.status_code == 200 else None


def test_cache_is_short_lived_and_revalidates(cached, db, clock):
    c, nurse, rel = cached
    assert names(c, nurse) == (200, ["Alice"])
    factories.patient(db, "Bob")
    assert names(c, nurse) == (200, ["Alice"])  # fresh cached answer
    assert names(c, rel) == (200, ["Alice"])  # the relative's own answer, not the nurse's
    clock.advance(TTL * 1.5)
    assert names(c, nurse) == (200, ["Alice"])  # stale, served while one refresh runs
    eventually(lambda: names(c, nurse) == (200, ["Alice", "Bob"]))  # refreshed
    clock.advance(TTL * 4)
    factories.patient(db, "Cyd")
    assert names(c, nurse) == (200, ["Alice", "Bob", "Cyd"])  # too old to serve stale: computed


def test_only_successful_authenticated_writes_empty_the_cache(cached, db):
    """Nobody can empty the cache at will: anonymous, refused and failed requests leave it alone."""
    c, nurse, _ = cached
    names(c, nurse)
    factories.patient(db, "Bob")
    with db.session() as s:
        alice = s.scalar(select(Patient.id).where(Patient.display_name == "Alice"))
    assert c.options("/api/v1/patients").status_code == 204  # anonymous OPTIONS
    assert c.post("/api/v1/auth/token", json={"username": "nurse", "password": "wrong"}).status_code == 401
    assert (
        c.post("/api/v1/auth/password", headers=nurse, json={"current_password": "x", "new_password": "y"}).status_code
        >= 400
    )  # a failed write
    assert names(c, nurse) == (200, ["Alice"])
    r = c.post(f"/api/v1/patients/{alice}/snoozes", headers=nurse, json={"kind": "inactivity", "minutes": 5})
    assert r.status_code == 201
    assert names(c, nurse) == (200, ["Alice", "Bob"])


def test_revoked_session_is_not_served_for_long(cached, db, clock):
    c, nurse, _ = cached
    assert names(c, nurse)[0] == 200
    with db.write() as s:  # as another worker process would: logout elsewhere
        s.query(UserSession).update({UserSession.revoked_at: utcnow()})
    clock.advance(TTL * 1.5)
    names(c, nurse)  # at most one stale answer while the refresh finds the session gone
    eventually(lambda: names(c, nurse)[0] == 401)
