"""Passwords (Argon2id via pwdlib; rules in ``rules``), session tokens, CSRF tokens and throttling
of password checks (logins and password changes; the rules in ``settings``); who a request is
(:class:`Principal`) and which patients it may see.

:func:`login`, :func:`logout` and :func:`change_password` are what the ``/auth`` endpoints call: each
commits its transaction, a failed password check included (it counts towards the throttle).
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import math
import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import cache

from pwdlib import PasswordHash
from pwdlib.hashers.argon2 import Argon2Hasher
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts import rules
from carewatch.accounts.enums import STAFF, Role
from carewatch.accounts.models import User, fold_username
from carewatch.accounts.settings import AuthSettings
from carewatch.errors import ForbiddenError, InputError, NotFoundError, ThrottledError, UnauthorizedError
from carewatch.patients import repository as patients_repo
from carewatch.patients.models import Patient
from carewatch.store.models import utcnow

log = logging.getLogger("carewatch.auth")
TAKEN = "username taken (usernames are compared without regard to case)"

TOKEN_PREFIX = "cws"


@cache
def _hasher(time_cost: int, memory_kib: int) -> PasswordHash:
    return PasswordHash((Argon2Hasher(time_cost=time_cost, memory_cost=memory_kib),))


def password_hasher(settings: AuthSettings) -> PasswordHash:
    """Argon2id with the cost of ``settings``; hashes of another cost still verify (and are renewed at login)."""
    return _hasher(settings.password_hash_time_cost, settings.password_hash_memory_kib)


@cache
def _dummy_hash(time_cost: int, memory_kib: int) -> str:
    return _hasher(time_cost, memory_kib).hash("not a password of anyone")


def hash_password(password: str, settings: AuthSettings) -> str:
    return password_hasher(settings).hash(password)


def verify_password(password: str, password_hash: str, settings: AuthSettings) -> bool:
    return password_hasher(settings).verify(password, password_hash)


def check_password_rules(
    password: str, settings: AuthSettings, *, field: str = "password", user_inputs: tuple[str, ...] = ()
) -> None:
    """:class:`InputError` naming ``field`` with the reason when ``password`` may not be set (``rules``)."""
    problem = rules.password_problem(
        password,
        min_length=settings.min_password_length,
        min_score=settings.min_password_score,
        user_inputs=user_inputs,
    )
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


def new_user(
    session: Session, username: str, password: str, role: str, settings: AuthSettings, display_name: str = ""
) -> User:
    if role not in tuple(Role):
        raise InputError(f"unknown role; one of {', '.join(Role)}", field="role")
    username = normalized_username(username)
    check_password_rules(password, settings, user_inputs=(username, display_name))
    if accounts_repo.user_by_username(session, username) is not None:
        raise InputError(TAKEN, field="username")
    try:
        with session.begin_nested():  # the unique folded name decides a race
            return accounts_repo.create_user(session, username, hash_password(password, settings), role, display_name)
    except IntegrityError:
        raise InputError(TAKEN, field="username") from None


@dataclass(frozen=True)
class Principal:
    """Who sent a request: the user of a live session (a browser cookie or a bearer token)."""

    id: int
    username: str
    role: str
    session_id: int
    via: str  # "cookie" or "bearer"
    token: str

    @property
    def is_staff(self) -> bool:
        return self.role in STAFF


def visible_patient(session: Session, *, viewer: Principal, patient_id: int) -> Patient:
    """The patient if ``viewer`` may see them (staff: everyone; a relative: their linked patients);
    :class:`NotFoundError` otherwise (a relative learns nothing of others)."""
    patient = patients_repo.get_patient(session, patient_id)
    if patient is None or (not viewer.is_staff and not patients_repo.is_linked(session, patient_id, viewer.id)):
        raise NotFoundError("no such patient")
    return patient


def get_user(session: Session, *, user_id: int) -> User:
    user = accounts_repo.get_user(session, user_id)
    if user is None:
        raise NotFoundError("no such user")
    return user


class Throttled(ThrottledError):
    """A password check refused for now: too many failures lately; retry after ``retry_after_s``."""

    def __init__(self, retry_after_s: int, what: str = "failed logins") -> None:
        wait = f"{retry_after_s} second{'' if retry_after_s == 1 else 's'}"
        super().__init__(f"too many {what}: try again in {wait}", retry_after_s=retry_after_s)


@dataclass(frozen=True)
class Delay:
    wait_s: float
    rule: str  # "account and address", "account" or "address"
    failures: int


def _growing(over: int, settings: AuthSettings) -> float:
    return min(settings.throttle_base_delay_s * 2.0 ** min(over, 64), settings.throttle_max_delay_s)


def throttle_delay(
    session: Session, username: str, address: str, now: datetime, settings: AuthSettings
) -> Delay | None:
    """How long the folded ``username`` must wait from ``address`` before its next password check (None: not).

    The rules are those of :mod:`carewatch.accounts.settings`: a growing delay
    per (account, address) pair; beyond the account-wide or address-wide
    caps a delay for addresses that have not logged in to the account lately.
    """
    since = now - timedelta(seconds=settings.throttle_window_s)
    delays: list[Delay] = []
    pair = accounts_repo.failures(session, since, username=username, address=address, after_success=True)
    if pair.count >= settings.throttle_free_failures and pair.last_at is not None:
        gap = _growing(pair.count - settings.throttle_free_failures, settings)
        delays.append(Delay((pair.last_at - now).total_seconds() + gap, "account and address", pair.count))
    account = accounts_repo.failures(session, since, username=username)
    origin = accounts_repo.failures(session, since, address=address)
    over_account = account.count >= settings.max_failures_per_account
    over_origin = origin.count >= settings.max_failures_per_address
    if (over_account or over_origin) and not accounts_repo.logged_in_from(
        session, username, address, now - timedelta(seconds=settings.known_address_s)
    ):
        if over_account and account.last_at is not None:
            delays.append(
                Delay((account.last_at - now).total_seconds() + settings.account_delay_s, "account", account.count)
            )
        if over_origin and origin.last_at is not None:
            gap = _growing(origin.count - settings.max_failures_per_address, settings)
            delays.append(Delay((origin.last_at - now).total_seconds() + gap, "address", origin.count))
    delays = [d for d in delays if d.wait_s > 0]
    return max(delays, key=lambda d: d.wait_s) if delays else None


def _enforce(session: Session, username: str, address: str, now: datetime, settings: AuthSettings, action: str) -> None:
    delay = throttle_delay(session, username, address, now, settings)
    if delay is None:
        return
    retry = max(1, math.ceil(delay.wait_s))
    log.warning(
        "%s throttled (%s rule, %d failures in %.0f s): account=%r address=%r retry_after=%d s",
        action,
        delay.rule,
        delay.failures,
        settings.throttle_window_s,
        username,
        address,
        retry,
    )
    raise Throttled(retry, "failed logins" if action == "login" else "wrong passwords")


class WrongCredentials(UnauthorizedError):
    """A login with a wrong username or password (or of a disabled user): recorded, and refused."""

    def __init__(self) -> None:
        super().__init__("wrong username or password")


@dataclass
class Login:
    user: User
    token: str
    session_id: int
    expires_at: datetime


def login(
    session: Session, *, username: str, password: str, kind: str, address: str, user_agent: str, settings: AuthSettings
) -> Login:
    """A new session (``kind`` cookie or bearer) for valid credentials; :class:`WrongCredentials` when they
    are wrong; :class:`Throttled` when delayed.

    The attempt is recorded and committed either way; a refused one is not
    (no password was checked).  A wrong username costs as much as a wrong
    password (a dummy hash is verified) and is throttled the same way.  A
    correct password whose hash has another cost than ``settings`` asks for is
    hashed again (raising the cost reaches every account at its next login).
    """
    folded = fold_username(username)
    accounts_repo.lock_login_attempts(session, folded)
    now = utcnow()
    _enforce(session, folded, address, now, settings, "login")
    user = accounts_repo.user_by_username(session, username)
    dummy = _dummy_hash(settings.password_hash_time_cost, settings.password_hash_memory_kib)
    ok, renewed = password_hasher(settings).verify_and_update(password, user.password_hash if user else dummy)
    ok = ok and user is not None and user.disabled_at is None
    accounts_repo.record_login_attempt(session, folded, address, ok, now)
    if not ok or user is None:
        session.commit()  # the failed check counts towards the throttle
        log.info("failed login: account=%r address=%r", folded, address)
        raise WrongCredentials
    if renewed:
        accounts_repo.renew_password_hash(session, user, renewed)
    token = f"{TOKEN_PREFIX}_{secrets.token_urlsafe(32)}"
    ttl = settings.cookie_ttl_s if kind == "cookie" else settings.token_ttl_s
    expires = now + timedelta(seconds=ttl)
    row = accounts_repo.create_session(
        session, user.id, token_hash(token), kind, expires, address=address, user_agent=user_agent
    )
    session.commit()
    return Login(user, token, row.id, expires)


def logout(session: Session, *, session_id: int) -> None:
    """End the session ``session_id`` (its cookie or token no longer works)."""
    accounts_repo.revoke_session(session, session_id, utcnow())
    session.commit()


def change_password(
    session: Session,
    *,
    user_id: int,
    session_id: int,
    current: str,
    new: str,
    settings: AuthSettings,
    address: str = "",
) -> int:
    """Set a new password of the user; their sessions other than ``session_id`` end. Returns how many ended.

    The current password is checked under the login throttle of (user,
    address): :class:`Throttled` while delayed; a wrong one is recorded and
    committed, and raises :class:`ForbiddenError`; a new password the rules refuse
    is an :class:`InputError` (nothing stored).
    """
    user = get_user(session, user_id=user_id)
    accounts_repo.lock_login_attempts(session, user.username_folded)
    now = utcnow()
    _enforce(session, user.username_folded, address, now, settings, "password change")
    if not verify_password(current, user.password_hash, settings):
        accounts_repo.record_login_attempt(session, user.username_folded, address, False, now)
        session.commit()  # the failed check counts towards the throttle
        log.info("wrong current password in a password change: account=%r address=%r", user.username_folded, address)
        raise ForbiddenError("current password is wrong")
    accounts_repo.record_login_attempt(session, user.username_folded, address, True, now)
    check_password_rules(new, settings, field="new_password", user_inputs=(user.username, user.display_name))
    if current == new:
        raise InputError("the new password is the current one", field="new_password")
    accounts_repo.set_password_hash(session, user, hash_password(new, settings))
    ended = accounts_repo.revoke_user_sessions(session, user.id, utcnow(), keep_id=session_id)
    session.commit()
    return ended
