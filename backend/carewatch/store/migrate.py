"""Apply the Alembic migrations through Alembic's command API.

The scripts are package data (``carewatch/migrations``, found through
``importlib.resources``), so an installed wheel or image migrates exactly as
a checkout does; ``CAREWATCH_MIGRATIONS_DIR`` points elsewhere.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from carewatch.errors import InputError
from carewatch.store.db import make_engine, normalise_url


def migrations_dir() -> Path:
    """Where the migration scripts are."""
    path = Path(os.environ.get("CAREWATCH_MIGRATIONS_DIR") or str(files("carewatch") / "migrations"))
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
