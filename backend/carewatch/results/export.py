"""JSON or CSV: the ``format`` query parameter (or ``Accept: text/csv``) chooses."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from typing import Any, Literal

from fastapi import Request
from fastapi.responses import JSONResponse, Response

Format = Literal["json", "csv"]


def wants_csv(request: Request, format: Format | None) -> bool:
    if format is not None:
        return format == "csv"
    return "text/csv" in request.headers.get("accept", "")


def csv_response(header: list[str], rows: Iterable[Iterable[Any]], filename: str) -> Response:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return Response(
        buf.getvalue(),
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


def json_response(body: dict[str, Any] | list[Any]) -> JSONResponse:
    return JSONResponse(body)
