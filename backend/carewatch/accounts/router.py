"""``/auth``: login (cookie or bearer token), logout, who am I, password change."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from sqlalchemy.orm import Session

from carewatch.accounts import service
from carewatch.accounts.dependencies import COOKIE, CSRF_COOKIE, AuthSettingsDep, CurrentUser
from carewatch.accounts.schemas import CookieLogin, Credentials, PasswordChange, TokenLogin, UserOut
from carewatch.accounts.settings import AuthSettings
from carewatch.api.deps import SessionDep, SettingsDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.store.models import utcnow

router = APIRouter(prefix="/auth", tags=["auth"])


def _address(request: Request) -> str:
    """The client's address: the TCP peer, or what a trusted proxy says it is.

    uvicorn rewrites the peer from ``X-Forwarded-For`` only when the peer is
    one of ``CAREWATCH_TRUSTED_PROXIES`` (``carewatch serve`` passes them as
    ``forwarded_allow_ips``; with none, proxy headers are not read at all), so
    a client cannot pick the address it is throttled under.
    """
    return request.client.host if request.client else ""


def _login(request: Request, body: Credentials, session: Session, auth: AuthSettings, kind: str) -> service.Login:
    return service.login(
        session,
        username=body.username,
        password=body.password,
        kind=kind,
        address=_address(request),
        user_agent=request.headers.get("user-agent", ""),
        settings=auth,
    )


@router.post(
    "/login",
    response_model=CookieLogin,
    responses=responses(401, 422, 429),
    summary="Log in a browser: session cookie plus CSRF token",
)
def login(
    request: Request,
    response: Response,
    body: Credentials,
    session: WriteSessionDep,
    settings: SettingsDep,
    auth: AuthSettingsDep,
) -> CookieLogin:
    result = _login(request, body, session, auth, "cookie")
    secure = auth.cookie_secure
    if secure is None:
        secure = request.url.scheme == "https" or request.headers.get("x-forwarded-proto") == "https"
    max_age = int((result.expires_at - utcnow()).total_seconds())
    csrf = service.csrf_token(settings.pepper, result.token)
    response.set_cookie(
        COOKIE, result.token, max_age=max_age, httponly=True, secure=secure, samesite="strict", path="/"
    )
    response.set_cookie(CSRF_COOKIE, csrf, max_age=max_age, httponly=False, secure=secure, samesite="strict", path="/")
    return CookieLogin(user=UserOut.model_validate(result.user), csrf_token=csrf, expires_at=result.expires_at)


@router.post(
    "/token",
    response_model=TokenLogin,
    responses=responses(401, 422, 429),
    summary="Log in an API client: a bearer token",
)
def token(request: Request, body: Credentials, session: WriteSessionDep, auth: AuthSettingsDep) -> TokenLogin:
    result = _login(request, body, session, auth, "bearer")
    return TokenLogin(access_token=result.token, expires_at=result.expires_at, user=UserOut.model_validate(result.user))


@router.post("/logout", status_code=204, responses=responses(401, 403), summary="End this session")
def logout(user: CurrentUser, session: WriteSessionDep) -> Response:
    service.logout(session, session_id=user.session_id)
    response = Response(status_code=204)
    response.delete_cookie(COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserOut, responses=responses(401), summary="The logged-in user")
def me(user: CurrentUser, session: SessionDep) -> UserOut:
    return UserOut.model_validate(service.get_user(session, user_id=user.id))


@router.post(
    "/password",
    status_code=204,
    responses=responses(401, 403, 422, 429),
    summary="Change the password (other sessions end; throttled like logins)",
)
def change_password(
    request: Request, body: PasswordChange, user: CurrentUser, session: WriteSessionDep, auth: AuthSettingsDep
) -> Response:
    service.change_password(
        session,
        user_id=user.id,
        session_id=user.session_id,
        current=body.current_password,
        new=body.new_password,
        settings=auth,
        address=_address(request),
    )
    return Response(status_code=204)
