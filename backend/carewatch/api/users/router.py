"""``/users``: admins list, create, update, disable users and reset passwords."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query

from carewatch.api.auth import service
from carewatch.api.auth.dependencies import AdminUser, AuthSettingsDep
from carewatch.api.auth.schemas import Role, UserOut
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.api.users.schemas import UserCreate, UserUpdate
from carewatch.store import accounts
from carewatch.store import alerts as alert_store
from carewatch.store.models import utcnow

router = APIRouter(prefix="/users", tags=["users"], responses=responses(401, 403))
UserId = Annotated[int, Path(ge=1, le=2**31 - 1)]


@router.get("", response_model=list[UserOut], summary="List users")
def list_users(admin: AdminUser, session: SessionDep, role: Role | None = Query(default=None)) -> list[UserOut]:
    return [UserOut.model_validate(u) for u in accounts.list_users(session, role)]


@router.post("", response_model=UserOut, status_code=201, responses=responses(422), summary="Create a user")
def create_user(body: UserCreate, admin: AdminUser, session: WriteSessionDep, auth: AuthSettingsDep) -> UserOut:
    user = service.new_user(session, body.username, body.password, body.role, auth, body.display_name)
    session.commit()
    return UserOut.model_validate(user)


@router.get("/{user_id}", response_model=UserOut, responses=responses(404), summary="One user")
def get_user(user_id: UserId, admin: AdminUser, session: SessionDep) -> UserOut:
    user = accounts.get_user(session, user_id)
    if user is None:
        raise HTTPException(404, "no such user")
    return UserOut.model_validate(user)


@router.patch("/{user_id}", response_model=UserOut, responses=responses(404, 422),
              summary="Change role, name, disable/enable, or reset the password")
def update_user(user_id: UserId, body: UserUpdate, admin: AdminUser, session: WriteSessionDep,
                auth: AuthSettingsDep) -> UserOut:
    user = accounts.get_user(session, user_id)
    if user is None:
        raise HTTPException(404, "no such user")
    if user.id == admin.id and (body.disabled or (body.role and body.role != "admin")):
        raise HTTPException(422, "admins cannot disable or demote themselves")
    if body.password is not None:
        service.check_password_rules(body.password, auth, user_inputs=(
            user.username, body.display_name if body.display_name is not None else user.display_name))
    if body.display_name is not None:
        user.display_name = body.display_name
    if body.role is not None:
        user.role = body.role
    if body.disabled is not None:
        user.disabled_at = utcnow() if body.disabled else None
    if body.password is not None:
        accounts.set_password_hash(session, user, service.hash_password(body.password))
    if body.disabled or body.password is not None or body.role is not None:
        accounts.revoke_user_sessions(session, user.id, utcnow())
    if body.disabled or body.role is not None:  # the alerts they subscribed to stop with their access
        alert_store.revoke_subscriptions(session, user.username, "account disabled" if body.disabled
                                         else f"role changed to {user.role}")
    session.commit()
    return UserOut.model_validate(user)
