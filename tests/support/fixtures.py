"""Fixtures of the whole suite, registered by ``tests/conftest.py`` (``pytest_plugins``).

Databases: a migrated SQLite file per test or the session's PostgreSQL database
(the server on 127.0.0.1:5432, user postgres, trust auth, started with
``scripts/ensure-postgres.sh`` when it is down), emptied between tests.
Servers: the real app in-process (``client``) or under a real uvicorn
(``live_server``).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, inspect

from carewatch.accounts import service as auth_service
from carewatch.api.app import create_app
from carewatch.bench.api import seed_week
from carewatch.bench.net import free_port
from carewatch.devices import repository as devices_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.signal.boards import IMU, BoardKind
from carewatch.store import migrate
from carewatch.store.db import create_postgres_database, drop_postgres_database, make_engine
from tests.support.api import staff_and_relatives

REPO = Path(__file__).resolve().parents[2]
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
    if url in _EMPTIERS:
        _EMPTIERS.pop(url)[0].dispose()
    drop_postgres_database(PG_ADMIN_DSN, name)


_EMPTIERS: dict[str, tuple[Engine, str]] = {}


def truncate_all(url: str) -> None:
    """Empty every table but ``alembic_version`` and restart the id sequences (a PostgreSQL database shared by
    the session).  DELETE with the foreign-key triggers off (the suite connects as the superuser) takes a few
    milliseconds on the small tables of a test; TRUNCATE took 150 ms, a tenth of the quick loop."""
    if url not in _EMPTIERS:
        engine = make_engine(url)
        with engine.connect() as conn:
            tables = [name for name in inspect(conn).get_table_names() if name != "alembic_version"]
            sequences = list(
                conn.exec_driver_sql(
                    "SELECT sequence_name FROM information_schema.sequences WHERE sequence_schema = current_schema()"
                ).scalars()
            )
        statements = [f'DELETE FROM "{t}"' for t in tables] + [f'ALTER SEQUENCE "{q}" RESTART' for q in sequences]
        _EMPTIERS[url] = (engine, "; ".join(["SET LOCAL session_replication_role = replica", *statements]))
    engine, sql = _EMPTIERS[url]
    with engine.begin() as conn:
        conn.exec_driver_sql(sql)


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory) -> Path:
    """A migrated, empty SQLite file, copied by ``database_url`` (a copy costs a fraction of the migrations)."""
    path = tmp_path_factory.mktemp("template") / "carewatch.sqlite"
    migrate.upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def database_url(request, tmp_path):
    """A migrated, empty database: a SQLite file or the session's PostgreSQL database."""
    if request.param == "sqlite":
        path = tmp_path / "carewatch.sqlite"
        shutil.copyfile(request.getfixturevalue("sqlite_template"), path)
        return f"sqlite:///{path}"
    url = request.getfixturevalue("postgres_url")
    truncate_all(url)
    return url


@pytest.fixture
def db(env_database):
    """A :class:`carewatch.store.db.Database` on ``database_url``, with the settings pointing there too."""
    from carewatch.store.db import Database

    database = Database(env_database)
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
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._server = None
        self._thread = None

    def start(self) -> LiveServer:
        import threading
        import time

        import uvicorn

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


@pytest.fixture
def live_server(env_database):
    """A started :class:`LiveServer` on ``database_url`` (settings from the environment)."""
    server = LiveServer().start()
    yield server
    server.stop()


@pytest.fixture
def registered(env_database):
    """Three boards (radio ids 0xB0A1 the pair, 0xB0A2 one accelerometer, 0xB0A3 the IMU board) with device keys
    for the first two and a gateway key."""
    from carewatch.settings import get_settings
    from carewatch.store.db import Database

    db = Database(env_database)
    pepper = get_settings().pepper
    with db.write() as s:
        d1 = devices_repo.register_device(s, serial_number="CW-1", radio_id=0xB0A1, separation_m=0.1)
        d2 = devices_repo.register_device(s, serial_number="CW-2", radio_id=0xB0A2, n_sensors=1)
        d3 = devices_repo.register_device(
            s, serial_number="CW-3", radio_id=0xB0A3, kind=BoardKind.IMU, sampling_hz=IMU.sampling_hz
        )
        _, k1 = ingest_repo.create_api_key(s, pepper, device_id=d1.id)
        _, k2 = ingest_repo.create_api_key(s, pepper, device_id=d2.id)
        _, kg = ingest_repo.create_api_key(s, pepper, label="gw")
    db.dispose()
    return {
        "device1": d1.id,
        "device2": d2.id,
        "device3": d3.id,
        "key1": k1,
        "key2": k2,
        "gateway_key": kg,
        "url": env_database,
    }


@pytest.fixture
def api_env(env_database, monkeypatch):
    """``env_database`` plus what the API tests want: private webhook targets allowed, no response cache."""
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")
    monkeypatch.setenv("CAREWATCH_API_CACHE_TTL_S", "0")  # tests write behind the API's back; test_api_cache
    return env_database


@pytest.fixture
def client(api_env):
    """The real app in-process (Starlette's TestClient runs its lifespan: migrations, engine)."""
    with TestClient(create_app(), base_url="http://testserver") as c:
        yield c


@pytest.fixture
def world(client, db):
    """Two patients with a day and a half of results; admin, nurse and one relative per patient."""
    end = datetime.now(UTC)
    p1, p2 = seed_week(db, patients=2, days=1, end=end)
    ids, headers = staff_and_relatives(db, p1, p2)
    return {"p1": p1, "p2": p2, "users": ids, "h": headers, "end": end}


class FakeClock:
    """A clock that moves only when told: delays pass at once, however slow the machine is."""

    def __init__(self, start: datetime | None = None) -> None:
        self.now = start or datetime.now(UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


@pytest.fixture
def login_clock(monkeypatch) -> FakeClock:
    """The login throttle's clock (``accounts.service.utcnow``; in-process servers only)."""
    fake = FakeClock()
    monkeypatch.setattr(auth_service, "utcnow", fake)
    return fake
