"""Tables of the accounts domain: users, sessions and login attempts."""

from __future__ import annotations

import unicodedata
from datetime import datetime

from sqlalchemy import BigInteger, ForeignKey, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column, validates

from carewatch.store.models import Base, utcnow
from carewatch.windows.models import WindowResult


def fold_username(username: str) -> str:
    """The key an account is known by: NFKC-normalised, case-folded (``ADMIN``, ``ａｄｍｉｎ`` → ``admin``)."""
    return unicodedata.normalize("NFKC", username).casefold()


# The API reads a patient's results by time range (speed history, live status).
Index("ix_window_results_patient_start", WindowResult.patient_id, WindowResult.start_at)


class User(Base):
    """An account; ``username`` as written (NFKC), ``username_folded`` its unique case-insensitive key."""

    __tablename__ = "users"
    __table_args__ = (Index("uq_users_username_folded", "username_folded", unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    username_folded: Mapped[str] = mapped_column(String(256), server_default="")
    display_name: Mapped[str] = mapped_column(String(200), default="")
    role: Mapped[str] = mapped_column(String(16))
    password_hash: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    password_changed_at: Mapped[datetime] = mapped_column(default=utcnow)
    disabled_at: Mapped[datetime | None]

    @validates("username")
    def _fold(self, _key: str, username: str) -> str:
        username = unicodedata.normalize("NFKC", username)
        self.username_folded = fold_username(username)
        return username


class UserSession(Base):
    """A login: a browser cookie or a bearer token for an API client."""

    __tablename__ = "user_sessions"

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime]
    last_seen_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None]
    address: Mapped[str] = mapped_column(String(64), default="")
    user_agent: Mapped[str] = mapped_column(String(200), default="")


class LoginAttempt(Base):
    """One password check (a login, or ``POST /auth/password``'s current password) of the folded
    ``username`` from ``address``; failures in a recent window throttle the pair, the account and the address."""

    __tablename__ = "login_attempts"
    __table_args__ = (
        Index("ix_login_attempts_username_at", "username", "at"),
        Index("ix_login_attempts_address_at", "address", "at"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    username: Mapped[str] = mapped_column(String(64))
    address: Mapped[str] = mapped_column(String(64))
    at: Mapped[datetime] = mapped_column(default=utcnow)
    success: Mapped[bool] = mapped_column(default=False)
