"""Shared fixtures: a migrated database on SQLite (a temporary file) and on PostgreSQL.

The PostgreSQL side uses the server on 127.0.0.1:5432 (user postgres, trust
auth), started with ``scripts/ensure-postgres.sh`` when it is down, and a
fresh database created for the test session; tables are emptied between tests.
"""

from __future__ import annotations

import os
import socket
import subprocess
import uuid
from pathlib import Path

import pytest
from sqlalchemy import inspect

from carewatch.store import migrate
from carewatch.store.db import create_postgres_database, drop_postgres_database, make_engine

REPO = Path(__file__).resolve().parents[1]
PG_ADMIN_DSN = os.environ.get("CAREWATCH_TEST_PG", "postgresql://postgres@127.0.0.1:5432/postgres")


def _pg_up() -> bool:
    try:
        with socket.create_connection(("127.0.0.1", 5432), timeout=1):
            return True
    except OSError:
        return False


@pytest.fixture(scope="session")
def postgres_url():
    """URL of a fresh PostgreSQL database, migrated, dropped after the session."""
    if not _pg_up():
        subprocess.run([str(REPO / "scripts" / "ensure-postgres.sh")], check=True)
    name = f"carewatch_test_{uuid.uuid4().hex[:10]}"
    url = create_postgres_database(PG_ADMIN_DSN, name)
    migrate.upgrade(url)
    yield url
    drop_postgres_database(PG_ADMIN_DSN, name)


def _truncate(url: str) -> None:
    engine = make_engine(url)
    with engine.begin() as conn:
        tables = [name for name in inspect(conn).get_table_names() if name != "alembic_version"]
        conn.exec_driver_sql("TRUNCATE " + ", ".join(f'"{t}"' for t in tables) + " RESTART IDENTITY CASCADE")
    engine.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database_url(request, tmp_path):
    """A migrated, empty database: a SQLite file or the session's PostgreSQL database."""
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'carewatch.sqlite'}"
        migrate.upgrade(url)
        return url
    url = request.getfixturevalue("postgres_url")
    _truncate(url)
    return url


@pytest.fixture
def db(database_url):
    """A :class:`carewatch.store.db.Database` on ``database_url``."""
    from carewatch.store.db import Database

    database = Database(database_url)
    yield database
    database.dispose()


@pytest.fixture
def env_database(database_url, tmp_path, monkeypatch):
    """Point ``carewatch.settings`` at ``database_url`` with a test pepper."""
    monkeypatch.setenv("DATABASE_URL", database_url)
    monkeypatch.setenv("CAREWATCH_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("CAREWATCH_SECRET_KEY", "test-pepper")
    return database_url


class LiveServer:
    """A real uvicorn serving ``create_app()`` on 127.0.0.1 in a background thread."""

    def __init__(self, port: int = 0) -> None:
        self.port = port or _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._server = None
        self._thread = None

    def start(self) -> "LiveServer":
        import threading
        import time

        import uvicorn

        from carewatch.api.app import create_app

        config = uvicorn.Config(create_app(), host="127.0.0.1", port=self.port, log_level="warning", lifespan="on")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 20
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
            self._thread.join(10)
            self._server = None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def live_server(env_database):
    """A started :class:`LiveServer` on ``database_url`` (settings from the environment)."""
    server = LiveServer().start()
    yield server
    server.stop()


@pytest.fixture
def registered(env_database):
    """Two boards (radio ids 0xB0A1 two-sensor, 0xB0A2 one-sensor) with device keys and a gateway key."""
    from carewatch.settings import get_settings
    from carewatch.store import queries
    from carewatch.store.db import Database

    db = Database(env_database)
    pepper = get_settings().pepper
    with db.write() as s:
        d1 = queries.register_device(s, serial_number="CW-1", radio_id=0xB0A1, separation_m=0.1)
        d2 = queries.register_device(s, serial_number="CW-2", radio_id=0xB0A2, n_sensors=1)
        _, k1 = queries.create_api_key(s, pepper, device_id=d1.id)
        _, k2 = queries.create_api_key(s, pepper, device_id=d2.id)
        _, kg = queries.create_api_key(s, pepper, label="gw")
    db.dispose()
    return {"device1": d1.id, "device2": d2.id, "key1": k1, "key2": k2, "gateway_key": kg, "url": env_database}
