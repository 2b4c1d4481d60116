"""The CareWatch web application: ``create_app()`` mounts one router per domain under ``/api/v1``."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from carewatch.api import frontend, mount
from carewatch.reports.pool import RenderPool
from carewatch.settings import Settings, get_settings
from carewatch.store import migrate
from carewatch.store.db import Database

API_PREFIX = "/api/v1"


def create_app(settings: Settings | None = None) -> FastAPI:
    """A FastAPI app; migrations are applied on start unless ``migrate_on_start`` is off."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if settings.migrate_on_start:
            migrate.upgrade(settings.database_url)
        app.state.db = Database(settings.database_url)
        # made here, on the loop that serves requests (its waiters are that loop's futures)
        app.state.render_pool = RenderPool(concurrency=settings.api.render_concurrency, queue=settings.api.render_queue)
        app.openapi()  # the routes and their schema (read for the allowed methods) before the first request
        try:
            yield
        finally:
            app.state.db.dispose()

    # /openapi.json, /docs and /redoc are served by carewatch.api.docs (access by setting, no CDN)
    app = FastAPI(
        title="CareWatch", version="0.1.0", lifespan=lifespan, openapi_url=None, docs_url=None, redoc_url=None
    )
    app.state.settings = settings
    mount.install(app, API_PREFIX)
    frontend.mount(app, settings.api)  # the dashboard at / and plotly.js, after the API routes
    return app
