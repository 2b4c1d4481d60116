"""Passwords (Argon2id via pwdlib; rules in ``rules``), session tokens, CSRF tokens and throttling
of password checks (logins and password changes; the rules in ``settings``)."""

from __future__ import annotations

import hashlib
import hmac
import logging
import math
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from pwdlib import PasswordHash
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from carewatch.api.auth import rules
from carewatch.api.auth.settings import AuthSettings
from carewatch.errors import InputError
from carewatch.store import accounts
from carewatch.store.account_models import ROLES, User, fold_username
from carewatch.store.models import utcnow

log = logging.getLogger("carewatch.auth")
TAKEN = "username taken (usernames are compared without regard to case)"

_hasher = PasswordHash.recommended()
_DUMMY_HASH = _hasher.hash("not a password of anyone")
TOKEN_PREFIX = "cws"


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password: str, password_hash: str) -> bool:
    return _hasher.verify(password, password_hash)


def check_password_rules(password: str, settings: AuthSettings, *, field: str = "password",
                         user_inputs: tuple[str, ...] = ()) -> None:
    """:class:`InputError` naming ``field`` with the reason when ``password`` may not be set (``rules``)."""
    problem = rules.password_problem(password, min_length=settings.min_password_length,
                                     min_score=settings.min_password_score, user_inputs=user_inputs)
    if problem:
        raise InputError(problem, field=field)


def normalized_username(raw: str) -> str:
    """The NFKC form of a new username; :class:`InputError` when it is not allowed."""
    try:
        return rules.check_username(raw)
    except ValueError as exc:
        raise InputError(str(exc), field="username") from None


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def csrf_token(pepper: bytes, token: str) -> str:
    return hmac.new(pepper, b"csrf:" + token.encode(), hashlib.sha256).hexdigest()


def new_user(session: Session, username: str, password: str, role: str, settings: AuthSettings,
             display_name: str = "") -> User:
    if role not in ROLES:
        raise InputError(f"unknown role; one of {', '.join(ROLES)}", field="role")
    username = normalized_username(username)
    check_password_rules(password, settings, user_inputs=(username, display_name))
    if accounts.user_by_username(session, username) is not None:
        raise InputError(TAKEN, field="username")
    try:
        with session.begin_nested():  # the unique folded name decides a race
            return accounts.create_user(session, username, hash_password(password), role, display_name)
    except IntegrityError:
        raise InputError(TAKEN, field="username") from None


class Throttled(Exception):
    def __init__(self, retry_after_s: int, what: str = "failed logins") -> None:
        super().__init__(f"too many {what}; try again in {retry_after_s} s")
        self.retry_after_s = retry_after_s


@dataclass(frozen=True)
class Delay:
    wait_s: float
    rule: str  # "account and address", "account" or "address"
    failures: int


def _growing(over: int, settings: AuthSettings) -> float:
    return min(settings.throttle_base_delay_s * 2.0 ** min(over, 64), settings.throttle_max_delay_s)


def throttle_delay(session: Session, username: str, address: str, now: datetime, settings: AuthSettings
                   ) -> Delay | None:
    """How long the folded ``username`` must wait from ``address`` before its next password check (None: not).

    The rules are those of :mod:`carewatch.api.auth.settings`: a growing delay
    per (account, address) pair; beyond the account-wide or address-wide
    caps a delay for addresses that have not logged in to the account lately.
    """
    since = now - timedelta(seconds=settings.throttle_window_s)
    delays: list[Delay] = []
    pair = accounts.failures(session, since, username=username, address=address, after_success=True)
    if pair.count >= settings.throttle_free_failures:
        gap = _growing(pair.count - settings.throttle_free_failures, settings)
        delays.append(Delay((pair.last_at - now).total_seconds() + gap, "account and address", pair.count))
    account = accounts.failures(session, since, username=username)
    origin = accounts.failures(session, since, address=address)
    over_account = account.count >= settings.max_failures_per_account
    over_origin = origin.count >= settings.max_failures_per_address
    if (over_account or over_origin) and not accounts.logged_in_from(
            session, username, address, now - timedelta(seconds=settings.known_address_s)):
        if over_account:
            delays.append(Delay((account.last_at - now).total_seconds() + settings.account_delay_s, "account",
                                account.count))
        if over_origin:
            gap = _growing(origin.count - settings.max_failures_per_address, settings)
            delays.append(Delay((origin.last_at - now).total_seconds() + gap, "address", origin.count))
    delays = [d for d in delays if d.wait_s > 0]
    return max(delays, key=lambda d: d.wait_s) if delays else None


def _enforce(session: Session, username: str, address: str, now: datetime, settings: AuthSettings,
             action: str) -> None:
    delay = throttle_delay(session, username, address, now, settings)
    if delay is None:
        return
    retry = max(1, math.ceil(delay.wait_s))
    log.warning("%s throttled (%s rule, %d failures in %.0f s): account=%r address=%r retry_after=%d s",
                action, delay.rule, delay.failures, settings.throttle_window_s, username, address, retry)
    raise Throttled(retry, "failed logins" if action == "login" else "wrong passwords")


@dataclass
class Login:
    user: User
    token: str
    session_id: int
    expires_at: datetime


def login(session: Session, username: str, password: str, *, kind: str, address: str, user_agent: str,
          settings: AuthSettings) -> Login | None:
    """A new session for valid credentials; None when they are wrong; :class:`Throttled` when delayed.

    The attempt is recorded either way (the caller commits); a refused one is
    not (no password was checked).  A wrong username costs as much as a wrong
    password (a dummy hash is verified) and is throttled the same way.
    """
    folded = fold_username(username)
    accounts.lock_login_attempts(session, folded)
    now = utcnow()
    _enforce(session, folded, address, now, settings, "login")
    user = accounts.user_by_username(session, username)
    ok = verify_password(password, user.password_hash if user else _DUMMY_HASH) and user is not None
    ok = ok and user.disabled_at is None
    accounts.record_login_attempt(session, folded, address, ok, now)
    if not ok:
        log.info("failed login: account=%r address=%r", folded, address)
        return None
    token = f"{TOKEN_PREFIX}_{secrets.token_urlsafe(32)}"
    ttl = settings.cookie_ttl_s if kind == "cookie" else settings.token_ttl_s
    expires = now + timedelta(seconds=ttl)
    row = accounts.create_session(session, user.id, token_hash(token), kind, expires, address=address,
                                  user_agent=user_agent)
    return Login(user, token, row.id, expires)


def change_password(session: Session, user: User, current: str, new: str, session_id: int,
                    settings: AuthSettings, *, address: str = "") -> int:
    """Set a new password; the other sessions of the user end. Returns how many ended.

    The current password is checked under the login throttle of (user,
    address): :class:`Throttled` while delayed; a wrong one is recorded (the
    caller commits it) and raises ``PermissionError``.
    """
    accounts.lock_login_attempts(session, user.username_folded)
    now = utcnow()
    _enforce(session, user.username_folded, address, now, settings, "password change")
    if not verify_password(current, user.password_hash):
        accounts.record_login_attempt(session, user.username_folded, address, False, now)
        log.info("wrong current password in a password change: account=%r address=%r", user.username_folded,
                 address)
        raise PermissionError("current password is wrong")
    accounts.record_login_attempt(session, user.username_folded, address, True, now)
    check_password_rules(new, settings, field="new_password", user_inputs=(user.username, user.display_name))
    if current == new:
        raise InputError("the new password is the current one", field="new_password")
    accounts.set_password_hash(session, user, hash_password(new))
    return accounts.revoke_user_sessions(session, user.id, utcnow(), keep_id=session_id)
