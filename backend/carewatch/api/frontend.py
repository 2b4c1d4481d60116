"""The caregiver dashboard: static files of ``frontend/`` at ``/`` and plotly.js at ``/vendor/plotly.min.js``.

The frontend is plain HTML/CSS/JS modules (no build step).  Its directory is
resolved in this order: ``CAREWATCH_FRONTEND_DIR`` if set, otherwise the
repository's ``frontend/`` next to ``backend/`` (the service runs from a
checkout or an editable install; the files are not package data).  plotly.js
comes from the installed ``plotly`` Python package
(``plotly/package_data/plotly.min.js``), so the dashboard works offline and
never loads anything from a CDN.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, FastAPI, HTTPException
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from carewatch.api.settings import ApiSettings

REPO_FRONTEND = Path(__file__).resolve().parents[3] / "frontend"


def frontend_dir() -> Path:
    """The directory served at ``/``."""
    override = ApiSettings().frontend_dir
    return Path(override) if override else REPO_FRONTEND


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
    if directory.is_dir():
        app.mount("/", _Static(directory=directory, html=True), name="frontend")
