"""``/patients/{id}/report``: the clinical report of a period, as a printable page or a PDF; ``/digest``: the
day in plain words (staff and the patient's relatives)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, Response

from carewatch.accounts.dependencies import CurrentUser, VisiblePatient
from carewatch.api.deps import SessionDep
from carewatch.api.problems import responses
from carewatch.reports import digest, render, service
from carewatch.reports.enums import ReportFormat
from carewatch.reports.schemas import DigestOut
from carewatch.store.models import utcnow
from carewatch.timebounds import BoundedDate

router = APIRouter(prefix="/patients/{patient_id}", tags=["reports"])


@router.get(
    "/report",
    response_class=Response,
    responses={
        200: {"content": {"text/html": {}, "application/pdf": {}}, "description": "The report"},
        **responses(404, 422, 503),
    },
    summary="Clinical report: gait speed, activity, night, walking patterns, falls and alerts, completeness",
)
def report(
    request: Request,
    patient: VisiblePatient,
    user: CurrentUser,
    session: SessionDep,
    first_day: Annotated[
        BoundedDate | None, Query(alias="from", description="Default: 6 days before to; not after the patient's today.")
    ] = None,
    last_day: Annotated[
        BoundedDate | None, Query(alias="to", description="Default and latest: the patient's today.")
    ] = None,
    format: ReportFormat = ReportFormat.HTML,
) -> Response:
    body = service.clinical_report(
        session, patient=patient, first_day=first_day, last_day=last_day, staff=user.is_staff, now=utcnow()
    )
    first, last = body.first_day, body.last_day
    page = render.html(body, pdf_href=f"{request.url.path}?from={first}&to={last}&format=pdf")
    if format == ReportFormat.HTML:
        return Response(page, media_type="text/html; charset=utf-8")
    try:
        document = render.pdf(page, chromium=request.app.state.settings.api.chromium)
    except render.RendererMissing as exc:
        raise HTTPException(503, str(exc)) from None
    name = f"carewatch-report-{patient.id}-{first}-{last}.pdf"
    return Response(
        document, media_type="application/pdf", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get(
    "/digest",
    response_model=DigestOut,
    responses=responses(404),
    summary="Today, the night (going on or the last), the week and today's alerts in plain words (a relative's view)",
)
def day_digest(patient: VisiblePatient, session: SessionDep) -> DigestOut:
    return digest.digest(session, patient=patient, now=utcnow())
