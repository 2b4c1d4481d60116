from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from carewatch.accounts.enums import Role
from carewatch.accounts.rules import check_username

# NFKC-normalised, then 1-64 of A-Z a-z 0-9 . _ @ - (rules.check_username, with a reason a person reads)
Username = Annotated[str, Field(min_length=1, max_length=64, examples=["alice"]), AfterValidator(check_username)]


class Credentials(BaseModel):
    username: Username
    password: str = Field(min_length=1, max_length=1024)


class UserOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    username: str
    display_name: str
    role: Role
    created_at: datetime
    disabled_at: datetime | None = None


class CookieLogin(BaseModel):
    user: UserOut
    csrf_token: str
    expires_at: datetime


class TokenLogin(BaseModel):
    access_token: str
    token_type: Literal["bearer"] = "bearer"
    expires_at: datetime
    user: UserOut


class PasswordChange(BaseModel):
    current_password: str = Field(min_length=1, max_length=1024)
    new_password: str = Field(min_length=1, max_length=1024)
