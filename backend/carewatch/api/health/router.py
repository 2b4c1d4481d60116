"""``/healthz`` (alive), ``/readyz`` (database, migrations, worker heartbeat) and ``/metrics``."""

from __future__ import annotations


from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from sqlalchemy import text

from carewatch.store import migrate, results
from carewatch.store.models import utcnow

router = APIRouter(tags=["health"])
HEARTBEAT_MAX_AGE_S = 60.0  # default of CAREWATCH_READY_HEARTBEAT_MAX_AGE_S


@router.get("/healthz", summary="The process is alive")
def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/readyz", summary="Database reachable, migrations current, a worker beat recently",
            responses={503: {"description": "not ready; the body says which check failed"}})
def readyz(request: Request) -> JSONResponse:
    checks: dict[str, dict] = {}
    db = request.app.state.db
    try:
        with db.session() as s:
            s.execute(text("SELECT 1"))
            checks["database"] = {"ok": True}
            beat = results.newest_heartbeat(s)
    except Exception as exc:  # any driver error means not ready
        return JSONResponse({"status": "unavailable", "checks": {"database": {"ok": False, "error": str(exc)[:200]}}},
                            status_code=503)
    current = migrate.current_revision(db.engine)
    head = request.app.state.migration_head
    checks["migrations"] = {"ok": current == head, "current": current, "head": head}
    max_age = getattr(request.app.state, "heartbeat_max_age_s", HEARTBEAT_MAX_AGE_S)
    age = None if beat is None else (utcnow() - beat).total_seconds()
    checks["worker"] = {"ok": age is not None and age <= max_age, "last_heartbeat_age_s": age,
                        "max_age_s": max_age}
    ok = all(c["ok"] for c in checks.values())
    return JSONResponse({"status": "ready" if ok else "unavailable", "checks": checks},
                        status_code=200 if ok else 503)


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}}})
def metrics(request: Request) -> Response:
    return Response(generate_latest(request.app.state.metrics_registry), media_type=CONTENT_TYPE_LATEST)


