"""Delivery settings of webhooks and notification channels (``CAREWATCH_WEBHOOK_*``) and the site's mail
relay (``CAREWATCH_MAIL_*``)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

from carewatch.webhooks.enums import MailSecurity

# Delay before each attempt, s: immediately, 5 s, 5 min, 30 min, 2 h, 5 h, 10 h, 10 h.
RETRY_SCHEDULE_S = (0.0, 5.0, 300.0, 1800.0, 7200.0, 18000.0, 36000.0, 36000.0)


class MailSettings(BaseSettings):
    """The one outgoing mail relay of the site (``CAREWATCH_MAIL_*``): every e-mail subscription is sent
    through it, so a relative gives only an address.  Unset ``host``: no e-mail subscriptions."""

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_MAIL_", env_file=".env", extra="ignore")

    host: str | None = Field(default=None, description="The mail relay (SMTP server); unset: e-mail is off.")
    port: int | None = Field(
        default=None, ge=1, le=65535, description="Its port (unset: 587 for starttls, 465 for tls, 25 for none)."
    )
    security: MailSecurity = Field(
        default=MailSecurity.STARTTLS, description="starttls, tls (SMTPS) or none (a relay on this machine only)."
    )
    username: str | None = Field(default=None, description="Login at the relay (unset: no login).")
    password: SecretStr | None = Field(
        default=None, description="Its password; never shown (or put it in the file of CAREWATCH_MAIL_PASSWORD_FILE)."
    )
    password_file: Path | None = Field(
        default=None, description="A file holding the password (a container or systemd secret), read at each send."
    )
    from_address: str = Field(default="carewatch@localhost", description="The sender of every e-mail.")
    from_name: str = Field(default="CareWatch", description="The sender's name shown in mail programs.")
    timeout_s: float = Field(default=15.0, gt=0, description="Connect and read timeout at the relay.")
    confirm_ttl_s: float = Field(
        default=3 * 86400.0, gt=0, description="How long the link of a confirmation e-mail works."
    )

    @property
    def configured(self) -> bool:
        return bool(self.host)

    @property
    def effective_port(self) -> int:
        if self.port is not None:
            return self.port
        return {MailSecurity.STARTTLS: 587, MailSecurity.TLS: 465, MailSecurity.NONE: 25}[self.security]

    def secret(self) -> str | None:
        """The relay password: from ``password_file`` (stripped of its line end) or ``password``."""
        if self.password_file is not None:
            return self.password_file.read_text().strip()
        return None if self.password is None else self.password.get_secret_value()


class WebhookSettings(BaseSettings):
    """How webhooks and channels are delivered; every field is ``CAREWATCH_WEBHOOK_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_WEBHOOK_", env_file=".env", extra="ignore")

    timeout_s: float = Field(default=15.0, gt=0, description="Per-request timeout.")
    retry_schedule_s: tuple[float, ...] = Field(default=RETRY_SCHEDULE_S, description="Delay before each attempt.")
    jitter_fraction: float = Field(default=0.1, ge=0, le=0.5, description="Retries are delayed by ±this fraction.")
    disable_after_s: float = Field(default=5 * 86400.0, gt=0, description="An endpoint failing this long is disabled.")
    allow_private_targets: bool = Field(default=False, description="Allow loopback/private targets (tests, demo).")
    allow_unchecked_channels: bool = Field(
        default=False,
        description="Allow Apprise channels whose server CareWatch cannot check against the private-target rule.",
    )
    dashboard_url: str = Field(
        default="http://127.0.0.1:8000", description="The dashboard's address: base of the links in messages."
    )
    poll_s: float = Field(default=0.2, gt=0, description="How often due deliveries are looked for.")
    batch: int = Field(default=16, ge=1, description="Deliveries claimed at once.")
    concurrency: int = Field(default=8, ge=1, description="Deliveries sent at the same time.")
    response_head_bytes: int = Field(default=512, ge=0, description="Bytes of each response kept in the attempt log.")
    mail: MailSettings = Field(default_factory=MailSettings, description="CAREWATCH_MAIL_*: the mail relay.")
