"""``/users``: admins list, create, update, disable users and reset passwords."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from carewatch.accounts.dependencies import AdminUser, AuthSettingsDep
from carewatch.accounts.enums import Role
from carewatch.accounts.schemas import UserOut
from carewatch.api.deps import SessionDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.users import service
from carewatch.users.schemas import UserCreate, UserUpdate

router = APIRouter(prefix="/users", tags=["users"], responses=responses(401, 403))
UserId = Annotated[int, Path(ge=1, le=2**31 - 1)]


@router.get("", response_model=list[UserOut], summary="List users")
def list_users(admin: AdminUser, session: SessionDep, role: Role | None = Query(default=None)) -> list[UserOut]:
    return service.list_users(session, role=role)


@router.post("", response_model=UserOut, status_code=201, responses=responses(422), summary="Create a user")
def create_user(body: UserCreate, admin: AdminUser, session: WriteSessionDep, auth: AuthSettingsDep) -> UserOut:
    return service.create_user(session, new=body, auth=auth)


@router.get("/{user_id}", response_model=UserOut, responses=responses(404), summary="One user")
def get_user(user_id: UserId, admin: AdminUser, session: SessionDep) -> UserOut:
    return service.describe_user(session, user_id=user_id)


@router.patch(
    "/{user_id}",
    response_model=UserOut,
    responses=responses(404, 422),
    summary="Change role, name, disable/enable, or reset the password",
)
def update_user(
    user_id: UserId, body: UserUpdate, admin: AdminUser, session: WriteSessionDep, auth: AuthSettingsDep
) -> UserOut:
    return service.update_user(session, user_id=user_id, actor_id=admin.id, changes=body, auth=auth)
