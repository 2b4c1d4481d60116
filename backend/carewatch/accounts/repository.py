"""Every query of the accounts domain.  Functions take an open session and never commit."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime
from typing import Any, cast

from sqlalchemy import CursorResult, delete, func, select, text, update
from sqlalchemy.orm import Session

from carewatch.accounts.models import LoginAttempt, User, UserSession, fold_username
from carewatch.store.models import utcnow


def create_user(session: Session, username: str, password_hash: str, role: str, display_name: str = "") -> User:
    """A new account; ``username_folded`` (its unique key) is set from ``username`` by the model."""
    user = User(username=username, password_hash=password_hash, role=role, display_name=display_name)
    session.add(user)
    session.flush()
    return user


def user_by_username(session: Session, username: str) -> User | None:
    """The account whose folded name is that of ``username`` (``ADMIN`` finds ``admin``)."""
    return session.scalar(select(User).where(User.username_folded == fold_username(username)))


def users_by_username(session: Session, usernames: Iterable[str]) -> dict[str, User]:
    """The accounts of ``usernames`` (as written in audit trails), by those names; unknown ones left out."""
    folded = {fold_username(name): name for name in usernames}
    if not folded:
        return {}
    rows = session.scalars(select(User).where(User.username_folded.in_(folded)))
    return {folded[user.username_folded]: user for user in rows}


def get_user(session: Session, user_id: int) -> User | None:
    return session.get(User, user_id)


def users_by_id(session: Session, user_ids: Iterable[int]) -> dict[int, User]:
    ids = set(user_ids)
    return {user.id: user for user in session.scalars(select(User).where(User.id.in_(ids)))} if ids else {}


def list_users(session: Session, role: str | None = None) -> list[User]:
    q = select(User).order_by(User.id)
    if role is not None:
        q = q.where(User.role == role)
    return list(session.scalars(q))


def set_password_hash(session: Session, user: User, password_hash: str) -> None:
    user.password_hash, user.password_changed_at = password_hash, utcnow()
    session.flush()


def renew_password_hash(session: Session, user: User, password_hash: str) -> None:
    """The same password hashed at another cost (not a change of password)."""
    user.password_hash = password_hash
    session.flush()


def create_session(
    session: Session,
    user_id: int,
    token_hash: str,
    kind: str,
    expires_at: datetime,
    *,
    address: str = "",
    user_agent: str = "",
) -> UserSession:
    row = UserSession(
        user_id=user_id,
        token_hash=token_hash,
        kind=kind,
        expires_at=expires_at,
        address=address[:64],
        user_agent=user_agent[:200],
    )
    session.add(row)
    session.flush()
    return row


@dataclass(frozen=True, slots=True)
class LiveSession:
    session_id: int
    user_id: int
    username: str
    role: str
    expires_at: datetime


def live_session(session: Session, token_hash: str, now: datetime) -> LiveSession | None:
    """The unexpired, unrevoked session with this token hash, of an enabled user (columns only: hot path)."""
    row = session.execute(
        select(UserSession.id, User.id, User.username, User.role, UserSession.expires_at)
        .join(User, User.id == UserSession.user_id)
        .where(
            UserSession.token_hash == token_hash,
            UserSession.revoked_at.is_(None),
            UserSession.expires_at > now,
            User.disabled_at.is_(None),
        )
    ).one_or_none()
    if row is None:
        return None
    session_id, user_id, username, role, expires_at = row
    return LiveSession(session_id=session_id, user_id=user_id, username=username, role=role, expires_at=expires_at)


def revoke_session(session: Session, session_id: int, now: datetime) -> None:
    session.execute(update(UserSession).where(UserSession.id == session_id).values(revoked_at=now))


def revoke_user_sessions(session: Session, user_id: int, now: datetime, *, keep_id: int | None = None) -> int:
    q = update(UserSession).where(UserSession.user_id == user_id, UserSession.revoked_at.is_(None))
    if keep_id is not None:
        q = q.where(UserSession.id != keep_id)
    return cast(CursorResult[Any], session.execute(q.values(revoked_at=now))).rowcount


def purge_sessions(session: Session, before: datetime) -> int:
    """Delete sessions expired or revoked before ``before``, and login attempts older than it."""
    n = cast(CursorResult[Any], session.execute(delete(UserSession).where(UserSession.expires_at < before))).rowcount
    n += cast(CursorResult[Any], session.execute(delete(UserSession).where(UserSession.revoked_at < before))).rowcount
    session.execute(delete(LoginAttempt).where(LoginAttempt.at < before))
    return n


def record_login_attempt(session: Session, username: str, address: str, success: bool, at: datetime) -> None:
    session.add(LoginAttempt(username=username[:64], address=address[:64], success=success, at=at))
    session.flush()


@dataclass(frozen=True, slots=True)
class Failures:
    count: int
    last_at: datetime | None


def failures(
    session: Session,
    since: datetime,
    *,
    username: str | None = None,
    address: str | None = None,
    after_success: bool = False,
) -> Failures:
    """Failed attempts after ``since`` of a username, an address or the pair: how many, and the latest.

    ``after_success``: only those after the latest success of the same selection.
    """
    where = [LoginAttempt.at > since]
    if username is not None:
        where.append(LoginAttempt.username == username)
    if address is not None:
        where.append(LoginAttempt.address == address)
    if after_success:
        last_ok = session.scalar(select(func.max(LoginAttempt.at)).where(*where, LoginAttempt.success.is_(True)))
        if last_ok is not None:
            where.append(LoginAttempt.at > last_ok)
    count, last = session.execute(
        select(func.count(), func.max(LoginAttempt.at)).where(*where, LoginAttempt.success.is_(False))
    ).one()
    return Failures(count=int(count or 0), last_at=last)


def logged_in_from(session: Session, username: str, address: str, since: datetime) -> bool:
    """Whether the account logged in (or proved its password) from ``address`` after ``since``."""
    return (
        session.scalar(
            select(LoginAttempt.id)
            .where(
                LoginAttempt.username == username,
                LoginAttempt.address == address,
                LoginAttempt.at > since,
                LoginAttempt.success.is_(True),
            )
            .limit(1)
        )
        is not None
    )


def lock_login_attempts(session: Session, username: str) -> None:
    """Serialise the password checks of one account until the transaction ends.

    So concurrent guesses cannot all pass the throttle before any is recorded.
    PostgreSQL: a transaction-level advisory lock on the folded name; SQLite:
    nothing to do (write transactions start with ``BEGIN IMMEDIATE``).
    """
    if session.get_bind().dialect.name != "postgresql":
        return
    key = int.from_bytes(hashlib.sha256(b"login:" + username.encode()).digest()[:8], "big", signed=True)
    session.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": key})
