"""Apply the Alembic migrations through Alembic's command API.

The scripts live in ``migrations/`` at the repository root (next to
``alembic.ini``); ``CAREWATCH_MIGRATIONS_DIR`` points elsewhere, e.g. for a
deployment that ships them beside an installed package.
"""

from __future__ import annotations

import os
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from carewatch.errors import InputError
from carewatch.store.db import make_engine, normalise_url

REPO_MIGRATIONS = Path(__file__).resolve().parents[3] / "migrations"


def migrations_dir() -> Path:
    """Where the migration scripts are."""
    path = Path(os.environ.get("CAREWATCH_MIGRATIONS_DIR") or REPO_MIGRATIONS)
    if not (path / "env.py").is_file():
        raise InputError("migration scripts not found; set CAREWATCH_MIGRATIONS_DIR", path=path)
    return path


def alembic_config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(migrations_dir()))
    cfg.set_main_option("sqlalchemy.url", normalise_url(url).replace("%", "%%"))
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at ``url`` to ``revision``."""
    command.upgrade(alembic_config(url), revision)


def downgrade(url: str, revision: str) -> None:
    command.downgrade(alembic_config(url), revision)


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def is_current(url: str) -> bool:
    """True when the database is at the newest migration."""
    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    engine = make_engine(url)
    try:
        return current_revision(engine) == head
    finally:
        engine.dispose()
