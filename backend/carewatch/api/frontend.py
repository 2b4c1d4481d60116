"""The caregiver dashboard: static files of ``carewatch/frontend/`` at ``/`` and plotly.js at ``/vendor/plotly.min.js``.

The frontend is plain HTML/CSS/JS modules (no build step), shipped inside the
package (``carewatch/frontend``, package data) and found through
``importlib.resources``, so an installed wheel or image serves it exactly as
a checkout does; ``CAREWATCH_FRONTEND_DIR`` overrides it (a customised
dashboard).  plotly.js comes from the installed ``plotly`` Python package
(``plotly/package_data/plotly.min.js``), so the dashboard works offline and
never loads anything from a CDN.  A missing dashboard is an error at start,
not a silent API-only server.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, FastAPI, HTTPException
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from carewatch.api.settings import ApiSettings


def frontend_dir() -> Path:
    """The directory served at ``/``."""
    override = ApiSettings().frontend_dir
    return Path(override) if override else Path(str(files("carewatch") / "frontend"))


def plotly_js() -> Path:
    """plotly.min.js of the installed ``plotly`` package."""
    return Path(str(files("plotly") / "package_data" / "plotly.min.js"))


router = APIRouter(include_in_schema=False)


@router.get("/vendor/plotly.min.js")
def vendor_plotly() -> FileResponse:
    path = plotly_js()
    if not path.is_file():
        raise HTTPException(404, "plotly.min.js not found in the installed plotly package")
    return FileResponse(path, media_type="text/javascript", headers={"Cache-Control": "public, max-age=86400"})


class _Static(StaticFiles):
    """Static files that are revalidated on every load (no stale JS after an upgrade)."""

    def file_response(self, *args, **kwargs):
        response = super().file_response(*args, **kwargs)
        response.headers.setdefault("Cache-Control", "no-cache")
        return response


def mount(app: FastAPI) -> None:
    """Add the plotly route and mount the dashboard at ``/`` (call after the API routers)."""
    app.include_router(router)
    directory = frontend_dir()
    if not (directory / "index.html").is_file():
        raise RuntimeError(f"no dashboard at {directory} (index.html missing); check CAREWATCH_FRONTEND_DIR")
    app.mount("/", _Static(directory=directory, html=True), name="frontend")
