"""``/auth``: login (cookie or bearer token), logout, who am I, password change."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response, status

from carewatch.api.auth import service
from carewatch.api.auth.dependencies import COOKIE, CSRF_COOKIE, CurrentUser
from carewatch.api.auth.schemas import CookieLogin, Credentials, PasswordChange, TokenLogin, UserOut
from carewatch.api.deps import SessionDep, SettingsDep, WriteSessionDep
from carewatch.api.problems import responses
from carewatch.store import accounts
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


def _throttled(exc: service.Throttled) -> HTTPException:
    return HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, str(exc), headers={"Retry-After": str(exc.retry_after_s)})


def _login(request: Request, body: Credentials, session, kind: str) -> service.Login:
    settings = request.app.state.auth_settings
    try:
        result = service.login(session, body.username, body.password, kind=kind, address=_address(request),
                               user_agent=request.headers.get("user-agent", ""), settings=settings)
    except service.Throttled as exc:
        raise _throttled(exc) from None
    session.commit()
    if result is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password")
    return result


@router.post("/login", response_model=CookieLogin, responses=responses(401, 422, 429),
             summary="Log in a browser: session cookie plus CSRF token")
def login(request: Request, response: Response, body: Credentials, session: WriteSessionDep,
          settings: SettingsDep) -> CookieLogin:
    result = _login(request, body, session, "cookie")
    secure = request.app.state.auth_settings.cookie_secure
    if secure is None:
        secure = request.url.scheme == "https" or request.headers.get("x-forwarded-proto") == "https"
    max_age = int((result.expires_at - utcnow()).total_seconds())
    csrf = service.csrf_token(settings.pepper, result.token)
    response.set_cookie(COOKIE, result.token, max_age=max_age, httponly=True, secure=secure, samesite="strict",
                        path="/")
    response.set_cookie(CSRF_COOKIE, csrf, max_age=max_age, httponly=False, secure=secure, samesite="strict",
                        path="/")
    return CookieLogin(user=UserOut.model_validate(result.user), csrf_token=csrf, expires_at=result.expires_at)


@router.post("/token", response_model=TokenLogin, responses=responses(401, 422, 429),
             summary="Log in an API client: a bearer token")
def token(request: Request, body: Credentials, session: WriteSessionDep) -> TokenLogin:
    result = _login(request, body, session, "bearer")
    return TokenLogin(access_token=result.token, expires_at=result.expires_at,
                      user=UserOut.model_validate(result.user))


@router.post("/logout", status_code=204, responses=responses(401, 403), summary="End this session")
def logout(user: CurrentUser, response: Response, session: WriteSessionDep) -> Response:
    accounts.revoke_session(session, user.session_id, utcnow())
    session.commit()
    response = Response(status_code=204)
    response.delete_cookie(COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserOut, responses=responses(401), summary="The logged-in user")
def me(user: CurrentUser, session: SessionDep) -> UserOut:
    return UserOut.model_validate(accounts.get_user(session, user.id))


@router.post("/password", status_code=204, responses=responses(401, 403, 422, 429),
             summary="Change the password (other sessions end; throttled like logins)")
def change_password(request: Request, body: PasswordChange, user: CurrentUser, session: WriteSessionDep) -> Response:
    row = accounts.get_user(session, user.id)
    try:
        service.change_password(session, row, body.current_password, body.new_password, user.session_id,
                                request.app.state.auth_settings, address=_address(request))
    except service.Throttled as exc:
        raise _throttled(exc) from None
    except PermissionError as exc:
        session.commit()  # the failed check counts towards the throttle
        raise HTTPException(status.HTTP_403_FORBIDDEN, str(exc)) from None
    session.commit()
    return Response(status_code=204)
