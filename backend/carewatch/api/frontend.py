"""The caregiver dashboard: static files of ``carewatch/frontend/`` at ``/`` and plotly.js at ``/vendor/plotly.min.js``.

The frontend is plain HTML/CSS/JS modules (no build step), shipped inside the
package (``carewatch/frontend``, package data) and found through
``importlib.resources``, so an installed wheel or image serves it exactly as
a checkout does; ``CAREWATCH_FRONTEND_DIR`` overrides it (a customised
dashboard).  plotly.js is the cartesian partial bundle shipped in
``carewatch/api/vendor`` (the scatter and bar traces the dashboard draws: a
third of the full bundle's size, so a cold patient page parses 1.5 MB, not
4.8 MB), served gzipped, so the dashboard works offline and never loads
anything from a CDN.  A missing dashboard is an error at start,
not a silent API-only server.
"""

from __future__ import annotations

import gzip
from functools import cache
from importlib.resources import files
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles

from carewatch.api.settings import ApiSettings


def frontend_dir(settings: ApiSettings) -> Path:
    """The directory served at ``/``: ``CAREWATCH_FRONTEND_DIR`` or the package's dashboard."""
    override = settings.frontend_dir
    return Path(override) if override else Path(str(files("carewatch") / "frontend"))


def plotly_js() -> Path:
    """The vendored cartesian bundle of plotly.js (``carewatch/api/vendor/README.md``)."""
    return Path(str(files("carewatch") / "api" / "vendor" / "plotly-cartesian.min.js"))


router = APIRouter(include_in_schema=False)


@cache
def _gzipped(path: Path) -> bytes:
    return gzip.compress(path.read_bytes(), compresslevel=9, mtime=0)


@router.get("/vendor/plotly.min.js")
def vendor_plotly(request: Request) -> Response:
    path = plotly_js()
    if not path.is_file():
        raise HTTPException(404, "plotly-cartesian.min.js is missing from the installed carewatch package")
    headers = {"Cache-Control": "public, max-age=86400", "Vary": "Accept-Encoding"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(_gzipped(path), media_type="text/javascript", headers={**headers, "Content-Encoding": "gzip"})
    return FileResponse(path, media_type="text/javascript", headers=headers)


class _Static(StaticFiles):
    """Static files that are revalidated on every load (no stale JS after an upgrade)."""

    def file_response(self, *args: Any, **kwargs: Any) -> Response:
        response = super().file_response(*args, **kwargs)
        response.headers.setdefault("Cache-Control", "no-cache")
        return response


def mount(app: FastAPI, settings: ApiSettings) -> None:
    """Add the plotly route and mount the dashboard at ``/`` (call after the API routers)."""
    app.include_router(router)
    directory = frontend_dir(settings)
    if not (directory / "index.html").is_file():
        raise RuntimeError(f"no dashboard at {directory} (index.html missing); check CAREWATCH_FRONTEND_DIR")
    app.mount("/", _Static(directory=directory, html=True), name="frontend")
