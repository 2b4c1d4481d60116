"""Login and session settings (``CAREWATCH_AUTH_*``)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class AuthSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CAREWATCH_AUTH_", env_file=".env", extra="ignore")

    cookie_ttl_s: float = Field(default=12 * 3600.0, gt=0, description="Lifetime of a browser session.")
    token_ttl_s: float = Field(default=30 * 86400.0, gt=0, description="Lifetime of a bearer token.")
    throttle_window_s: float = Field(default=900.0, gt=0, description="Failed logins are counted over this span.")
    max_failures_per_account: int = Field(default=5, ge=1, description="Failed logins per account in the window before 429.")
    max_failures_per_address: int = Field(default=20, ge=1, description="Failed logins per client address in the window before 429.")
    cookie_secure: bool | None = Field(default=None, description="Force the Secure flag; default: when HTTPS.")
    min_password_length: int = Field(default=10, ge=8, description="Shortest password accepted.")
