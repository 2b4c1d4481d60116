"""API process settings (``CAREWATCH_API_*`` and a few paths), beside the service settings."""

from __future__ import annotations

from pathlib import Path

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from carewatch.api.enums import DocsAccess


class ApiSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CAREWATCH_API_", env_file=".env", extra="ignore")

    cache_ttl_s: float = Field(default=1.0, ge=0, description="Polling GETs of /api/v1/patients… are served from a cache shared per audience (staff role, or the relative) this young; a logout reaches other worker processes within this time (0 turns it off).")
    max_body_bytes: int = Field(
        default=64 * 1024, ge=1024,
        description="Largest request body of every route but /api/v1/ingest (CAREWATCH_INGEST_MAX_BODY_BYTES); larger ones get 413 before they are read.",
    )
    docs: DocsAccess = Field(
        default=DocsAccess.ADMINS,
        description="Who may read /openapi.json, /docs and /redoc: admins (signed in), public, or off (404).",
    )
    metrics_token_sha256: str | None = Field(
        default=None, pattern=r"^[0-9a-f]{64}$",
        description="SHA-256 (hex) of a bearer token that may read /metrics (Prometheus); `carewatch metrics-token` makes one. Admins may always read it.",
    )
    ready_heartbeat_max_age_s: float = Field(
        default=60.0, gt=0, validation_alias=AliasChoices("CAREWATCH_READY_HEARTBEAT_MAX_AGE_S"),
        description="/readyz fails when no worker beat this recently.",
    )
    frontend_dir: Path | None = Field(
        default=None, validation_alias=AliasChoices("CAREWATCH_FRONTEND_DIR"),
        description="Dashboard files (default: the frontend shipped in the package, carewatch/frontend).",
    )
    migrations_dir: Path | None = Field(
        default=None, validation_alias=AliasChoices("CAREWATCH_MIGRATIONS_DIR"),
        description="Alembic scripts (default: the ones shipped in the package, carewatch/migrations).",
    )
