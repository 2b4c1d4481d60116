from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, Field

from carewatch import names
from carewatch.accounts.enums import Role
from carewatch.accounts.schemas import Username

# Optional (the user name identifies the account); stripped, white space alone is no name (carewatch.names).
DisplayName = Annotated[str, Field(max_length=200), names.optional("the name")]


class UserCreate(BaseModel):
    username: Username
    password: str = Field(min_length=1, max_length=1024)
    role: Role
    display_name: DisplayName = ""


class UserUpdate(BaseModel):
    display_name: DisplayName | None = None
    role: Role | None = None
    disabled: bool | None = None
    password: str | None = Field(default=None, min_length=1, max_length=1024)
