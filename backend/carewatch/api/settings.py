"""API process settings (``CAREWATCH_API_*`` and a few paths), beside the service settings."""

from __future__ import annotations

from pathlib import Path

from pydantic import AliasChoices, Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class ApiSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CAREWATCH_API_", env_file=".env", extra="ignore")

    cache_ttl_s: float = Field(default=1.0, ge=0, description="Polling GETs of /api/v1/patients… are served from a cache shared per audience (staff role, or the relative) this young; a logout reaches other worker processes within this time (0 turns it off).")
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
        description="Dashboard files (default: frontend/ of the repository).",
    )
    migrations_dir: Path | None = Field(
        default=None, validation_alias=AliasChoices("CAREWATCH_MIGRATIONS_DIR"),
        description="Alembic scripts (default: migrations/ of the repository).",
    )
