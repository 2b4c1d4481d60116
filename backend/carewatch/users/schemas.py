from __future__ import annotations

from pydantic import BaseModel, Field

from carewatch.accounts.enums import Role
from carewatch.accounts.schemas import Username


class UserCreate(BaseModel):
    username: Username
    password: str = Field(min_length=1, max_length=1024)
    role: Role
    display_name: str = Field(default="", max_length=200)


class UserUpdate(BaseModel):
    display_name: str | None = Field(default=None, max_length=200)
    role: Role | None = None
    disabled: bool | None = None
    password: str | None = Field(default=None, min_length=1, max_length=1024)
