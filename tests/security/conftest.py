"""Fixtures of the security suite (``tests/security``): each finding of the probe against a real uvicorn.

``site`` is a started server (``create_app()`` under uvicorn on 127.0.0.1) on
a migrated SQLite file or the PostgreSQL test database, with two patients and
the four kinds of user the probe used (admin, nurse, two relatives, one per
patient) holding real bearer sessions, and an ``httpx.Client`` on its URL.
Set environment variables with ``monkeypatch`` *before* asking for ``site``
(the server reads its settings when it starts).
"""

from __future__ import annotations

from dataclasses import dataclass

import httpx
import pytest

from carewatch.patients import repository as patients_repo
from carewatch.store.db import Database
from tests.support.api import PASSWORD, staff_and_relatives


@dataclass
class Site:
    url: str
    db: Database
    http: httpx.Client
    p1: int
    p2: int
    users: dict[str, int]
    h: dict[str, dict[str, str]]  # role name -> bearer header

    def api(self, path: str) -> str:
        return f"{self.url}/api/v1{path}"


@pytest.fixture
def site(env_database, request):
    db = Database(env_database)
    with db.write() as s:
        p1 = patients_repo.create_patient(s, "Ada Lovelace").id
        p2 = patients_repo.create_patient(s, "Alan Turing").id
    users, headers = staff_and_relatives(db, p1, p2)
    server = request.getfixturevalue("live_server")
    with httpx.Client(base_url=server.url, timeout=30) as http:
        yield Site(server.url, db, http, p1, p2, users, headers)
    db.dispose()


@pytest.fixture
def password() -> str:
    return PASSWORD
