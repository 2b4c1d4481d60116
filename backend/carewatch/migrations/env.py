"""Alembic environment for CareWatch (SQLite and PostgreSQL).

The URL is taken from, in order: a connection passed in
``config.attributes["connection"]``, ``-x url=...``, the ``sqlalchemy.url``
option, or :class:`carewatch.settings.Settings`.  On PostgreSQL an advisory
lock serialises concurrent upgrades (several services starting at once).
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import text

from carewatch.settings import get_settings
from carewatch.store.db import make_engine
from carewatch.store.tables import metadata

MIGRATION_LOCK_KEY = 0x43415245  # "CARE"
config = context.config


def _url() -> str:
    return (
        context.get_x_argument(as_dictionary=True).get("url")
        or config.get_main_option("sqlalchemy.url")
        or get_settings().database_url
    )


def _run(connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=metadata,
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    if connection.dialect.name == "postgresql":
        connection.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": MIGRATION_LOCK_KEY})
    with context.begin_transaction():
        context.run_migrations()


def run_offline() -> None:
    context.configure(url=_url(), target_metadata=metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = make_engine(_url())
    try:
        with engine.connect() as conn:
            _run(conn)
            conn.commit()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
