"""Everything the REST API adds to ``create_app()``: problem details, settings on
``app.state``, the latency middleware and metrics registry, and the domain routers.
"""

from __future__ import annotations

from alembic.script import ScriptDirectory
from fastapi import APIRouter, FastAPI

from carewatch.alerts.settings import WebhookSettings
from carewatch.api import docs, problems
from carewatch.api.alerts.router import router as alerts_router
from carewatch.api.auth.router import router as auth_router
from carewatch.api.auth.settings import AuthSettings
from carewatch.api.cache import ResponseCache
from carewatch.api.calibration.router import router as calibration_router
from carewatch.api.devices.router import router as devices_router
from carewatch.api.health import metrics
from carewatch.api.health.router import router as health_router
from carewatch.api.ingest.router import router as ingest_router
from carewatch.api.patients.router import router as patients_router
from carewatch.api.results.router import router as results_router
from carewatch.api.security import AllowedMethods, BodyLimit, SecurityHeaders
from carewatch.api.settings import ApiSettings
from carewatch.api.users.router import router as users_router
from carewatch.api.webhooks.router import router as webhooks_router
from carewatch.store import migrate

PUBLIC_PATHS = frozenset({"/healthz", "/readyz", "/api/v1/auth/login", "/api/v1/auth/token"})  # no credential
ROUTERS: list[APIRouter] = [ingest_router, auth_router, users_router, patients_router, devices_router,
                            calibration_router, results_router, alerts_router, webhooks_router]


def install(app: FastAPI, api: APIRouter) -> None:
    """Add the API's routers to ``api`` (the ``/api/v1`` router) and its plumbing to ``app``."""
    problems.install(app)
    app.state.auth_settings = AuthSettings()
    app.state.webhook_settings = WebhookSettings()
    api_settings = ApiSettings()
    app.state.heartbeat_max_age_s = api_settings.ready_heartbeat_max_age_s
    app.state.metrics_token_sha256 = api_settings.metrics_token_sha256
    app.state.migration_head = ScriptDirectory.from_config(migrate.alembic_config("sqlite://")).get_current_head()
    registry, latency = metrics.make_registry(app)
    app.state.metrics_registry = registry
    app.state.docs_access = api_settings.docs
    app.add_middleware(ResponseCache)
    app.add_middleware(metrics.LatencyMiddleware, histogram_of=lambda: latency)
    app.add_middleware(AllowedMethods, routes=lambda: _routes(app))
    app.add_middleware(BodyLimit, limit_bytes=api_settings.max_body_bytes,
                       limits_by_path={f"{api.prefix}/ingest": app.state.settings.ingest_max_body_bytes})
    app.add_middleware(SecurityHeaders)
    app.include_router(health_router)
    app.include_router(docs.router)
    generate = app.openapi

    def openapi() -> dict:  # FastAPI caches the result in app.openapi_schema
        if app.openapi_schema is None:
            app.openapi_schema = problems.document_problems(generate(), public_paths=PUBLIC_PATHS)
        return app.openapi_schema

    app.openapi = openapi
    for router in ROUTERS:
        api.include_router(router)


def _routes(app: FastAPI) -> list[tuple[str, set[str]]]:
    """``(path template, methods)`` of every API operation (the schema lists them all) and of the docs."""
    paths = [(path, {m.upper() for m in ops}) for path, ops in app.openapi()["paths"].items()]
    return paths + [(path, {"GET"}) for path in ("/openapi.json", "/docs", "/redoc", "/docs/static/{name}")]
