"""User administration: list, create, change role or name, disable/enable, reset passwords.

The functions that change something commit their transaction; the others only read.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts import service as accounts_service
from carewatch.accounts.enums import Role
from carewatch.accounts.schemas import UserOut
from carewatch.accounts.settings import AuthSettings
from carewatch.errors import InputError
from carewatch.store.models import utcnow
from carewatch.users.schemas import UserCreate, UserUpdate
from carewatch.webhooks import service as webhooks_service


def list_users(session: Session, *, role: Role | None = None) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in accounts_repo.list_users(session, role)]


def create_user(session: Session, *, new: UserCreate, auth: AuthSettings) -> UserOut:
    """A new account; :class:`InputError` for a taken name or a password the rules refuse."""
    user = accounts_service.new_user(session, new.username, new.password, new.role, auth, new.display_name)
    session.commit()
    return UserOut.model_validate(user)


def describe_user(session: Session, *, user_id: int) -> UserOut:
    return UserOut.model_validate(accounts_service.get_user(session, user_id=user_id))


def update_user(session: Session, *, user_id: int, actor_id: int, changes: UserUpdate, auth: AuthSettings) -> UserOut:
    """Apply ``changes`` made by the admin ``actor_id``, who may not disable or demote themselves.

    A new password, role or a disabled account ends the user's sessions; a new role or a disabled
    account also disables the webhook subscriptions they made (their alerts stop with their access).
    """
    user = accounts_service.get_user(session, user_id=user_id)
    if user.id == actor_id and (changes.disabled or (changes.role and changes.role != Role.ADMIN)):
        raise InputError("admins cannot disable or demote themselves")
    if changes.password is not None:
        accounts_service.check_password_rules(
            changes.password,
            auth,
            user_inputs=(
                user.username,
                changes.display_name if changes.display_name is not None else user.display_name,
            ),
        )
    if changes.display_name is not None:
        user.display_name = changes.display_name
    if changes.role is not None:
        user.role = changes.role
    if changes.disabled is not None:
        user.disabled_at = utcnow() if changes.disabled else None
    if changes.password is not None:
        accounts_repo.set_password_hash(session, user, accounts_service.hash_password(changes.password, auth))
    if changes.disabled or changes.password is not None or changes.role is not None:
        accounts_repo.revoke_user_sessions(session, user.id, utcnow())
    if changes.disabled or changes.role is not None:
        webhooks_service.revoke_subscriptions(
            session,
            user_id=user.id,
            reason="account disabled" if changes.disabled else f"role changed to {user.role}",
        )
    session.commit()
    return UserOut.model_validate(user)
