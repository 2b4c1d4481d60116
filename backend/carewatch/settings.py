"""Service settings, read from the environment (``CAREWATCH_*``, ``DATABASE_URL``).

The embedded default is a SQLite file ``carewatch.sqlite`` under
``CAREWATCH_DATA_DIR`` (default ``./data``); ``DATABASE_URL`` selects another
database, e.g. ``postgresql://user@host/carewatch``.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from functools import cached_property
from pathlib import Path

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from carewatch.accounts.settings import AuthSettings
from carewatch.alerts.settings import AlertSettings
from carewatch.api.settings import ApiSettings
from carewatch.limits.settings import LimitSettings
from carewatch.webhooks.settings import WebhookSettings
from carewatch.worker.settings import WorkerSettings

DEFAULT_RETENTION_DAYS = 30


class Settings(BaseSettings):
    """All knobs of the service; every field can be set as ``CAREWATCH_<NAME>``.

    The one settings object of a process: entry points (the CLI, ``create_app``) build it
    once and hand it, or the part a component needs (``auth``, ``api``, ``webhooks``,
    ``worker``, ``alerts``, ``limits``, each read from its own ``CAREWATCH_<PART>_*`` variables), to what they start.
    """

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_", env_file=".env", extra="ignore")

    data_dir: Path = Field(default=Path("./data"), description="Where the SQLite file, the secret key and spools live.")
    # The plugin flags every non-literal alias (it cannot type the __init__ keyword), default or not; the
    # cure it suggests, validate_by_name, would make pydantic-settings also read CAREWATCH_DATABASE_URL_OVERRIDE.
    database_url_override: str | None = Field(  # type: ignore[pydantic-alias]
        default=None,
        validation_alias=AliasChoices("DATABASE_URL", "CAREWATCH_DATABASE_URL"),
        description="SQLAlchemy URL, e.g. postgresql://user@host/carewatch (default: SQLite under the data dir).",
    )
    secret_key: str | None = Field(
        default=None,
        description="Server pepper for API-key hashes; generated under data_dir when unset.",
    )
    retention_days: int = Field(
        default=DEFAULT_RETENTION_DAYS, ge=1, description="Raw frames older than this are purged once analysed."
    )
    ingest_max_body_bytes: int = Field(default=32 * 1024 * 1024, ge=1024, description="Larger ingest bodies get 413.")
    ingest_max_frames: int = Field(default=1_000_000, ge=1, description="Most frames one ingest batch may carry.")
    ingest_max_future_s: float = Field(
        default=300.0,
        ge=0,
        le=86400,
        description="Frames sampled more than this far ahead of the server clock are rejected (time_in_future).",
    )
    chunk_frames: int = Field(default=1024, ge=16, le=4096, description="Frames per stored chunk row at most.")
    gateway_spool_max_mb: int = Field(
        default=4096,
        ge=8,
        description="A gateway's spool holds at most this much unforwarded link data; beyond it the oldest is dropped.",
    )
    migrate_on_start: bool = Field(default=True, description="The API applies migrations when it starts.")
    auth: AuthSettings = Field(default_factory=AuthSettings, description="CAREWATCH_AUTH_*: logins and sessions.")
    api: ApiSettings = Field(default_factory=ApiSettings, description="CAREWATCH_API_*: the HTTP API.")
    webhooks: WebhookSettings = Field(default_factory=WebhookSettings, description="CAREWATCH_WEBHOOK_*: delivery.")
    worker: WorkerSettings = Field(default_factory=WorkerSettings, description="CAREWATCH_WORKER_*: analysis.")
    alerts: AlertSettings = Field(default_factory=AlertSettings, description="CAREWATCH_ALERTS_*: alarm management.")
    limits: LimitSettings = Field(
        default_factory=LimitSettings,
        description="CAREWATCH_LIMITS_*: PDF reports and test deliveries per user and patient.",
    )

    @property
    def database_url(self) -> str:
        """The configured URL, or the SQLite file under ``data_dir``."""
        if self.database_url_override:
            return self.database_url_override
        return f"sqlite:///{(self.data_dir / 'carewatch.sqlite').resolve()}"

    @cached_property
    def pepper(self) -> bytes:
        """Key for API-key HMACs: ``secret_key`` or a file created once under ``data_dir``."""
        if self.secret_key:
            return self.secret_key.encode()
        path = self.data_dir / "secret_key"
        if not path.exists():
            self.data_dir.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".secret_key.{os.getpid()}")
            tmp.write_text(secrets.token_urlsafe(32))
            tmp.chmod(0o600)
            with contextlib.suppress(FileExistsError):
                os.link(tmp, path)  # atomic: the first process wins
            tmp.unlink()
        return path.read_text().strip().encode()


def get_settings() -> Settings:
    """Settings from the current environment."""
    return Settings()
