"""Passwords (Argon2id via pwdlib), session tokens, CSRF tokens and login throttling."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from pwdlib import PasswordHash
from sqlalchemy.orm import Session

from carewatch.api.auth.settings import AuthSettings
from carewatch.errors import InputError
from carewatch.store import accounts
from carewatch.store.account_models import ROLES, User
from carewatch.store.models import utcnow

_hasher = PasswordHash.recommended()
_DUMMY_HASH = _hasher.hash("not a password of anyone")
TOKEN_PREFIX = "cws"


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password: str, password_hash: str) -> bool:
    return _hasher.verify(password, password_hash)


def check_password_rules(password: str, settings: AuthSettings) -> None:
    if len(password) < settings.min_password_length:
        raise InputError(f"at least {settings.min_password_length} characters", field="password")


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def csrf_token(pepper: bytes, token: str) -> str:
    return hmac.new(pepper, b"csrf:" + token.encode(), hashlib.sha256).hexdigest()


def new_user(session: Session, username: str, password: str, role: str, settings: AuthSettings,
             display_name: str = "") -> User:
    if role not in ROLES:
        raise InputError(f"unknown role; one of {', '.join(ROLES)}", field="role")
    check_password_rules(password, settings)
    if accounts.user_by_username(session, username) is not None:
        raise InputError("username taken", field="username")
    return accounts.create_user(session, username, hash_password(password), role, display_name)


class Throttled(Exception):
    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"too many failed logins; try again in {retry_after_s} s")
        self.retry_after_s = retry_after_s


@dataclass
class Login:
    user: User
    token: str
    session_id: int
    expires_at: datetime


def login(session: Session, username: str, password: str, *, kind: str, address: str, user_agent: str,
          settings: AuthSettings) -> Login | None:
    """A new session for valid credentials; None when they are wrong; :class:`Throttled` when blocked.

    The attempt is recorded either way (the caller commits).  A wrong
    username costs as much as a wrong password (a dummy hash is verified).
    """
    now = utcnow()
    since = now - timedelta(seconds=settings.throttle_window_s)
    if (accounts.failures_since(session, since, username=username) >= settings.max_failures_per_account
            or accounts.failures_since(session, since, address=address) >= settings.max_failures_per_address):
        raise Throttled(int(settings.throttle_window_s))
    user = accounts.user_by_username(session, username)
    ok = verify_password(password, user.password_hash if user else _DUMMY_HASH) and user is not None
    ok = ok and user.disabled_at is None
    accounts.record_login_attempt(session, username, address, ok, now)
    if not ok:
        return None
    token = f"{TOKEN_PREFIX}_{secrets.token_urlsafe(32)}"
    ttl = settings.cookie_ttl_s if kind == "cookie" else settings.token_ttl_s
    expires = now + timedelta(seconds=ttl)
    row = accounts.create_session(session, user.id, token_hash(token), kind, expires, address=address,
                                  user_agent=user_agent)
    return Login(user, token, row.id, expires)


def change_password(session: Session, user: User, current: str, new: str, session_id: int,
                    settings: AuthSettings) -> int:
    """Set a new password; the other sessions of the user end. Returns how many ended."""
    if not verify_password(current, user.password_hash):
        raise PermissionError("current password is wrong")
    check_password_rules(new, settings)
    if current == new:
        raise InputError("the new password is the current one", field="new_password")
    accounts.set_password_hash(session, user, hash_password(new))
    return accounts.revoke_user_sessions(session, user.id, utcnow(), keep_id=session_id)
