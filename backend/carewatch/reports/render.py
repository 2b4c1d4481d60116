"""The clinical report as an HTML page that prints to clean A4 pages, and as a PDF of the same page.

Jinja2 renders the page (autoescaped: names are typed by people).  The PDF is
headless Chromium's own print-to-PDF of that page: the same engine the staff's
browsers use, so the PDF is what they would print, and no second layout engine
(WeasyPrint would need Pango and its own CSS subset).
"""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from jinja2 import Environment, PackageLoader, select_autoescape

from carewatch.reports import service
from carewatch.reports.service import ClinicalReport

_ENV = Environment(loader=PackageLoader("carewatch.reports"), autoescape=select_autoescape(["html"]))
PDF_TIMEOUT_S = 60.0
KEEP_ROWS = 3
"""Rows of a table kept together at its start and at its end when it breaks across pages."""


class RendererMissing(RuntimeError):
    """No Chromium to print the PDF with."""


@dataclass(frozen=True)
class Bar:
    x: float
    y: float
    w: float
    h: float
    cx: float
    y25: float
    y75: float
    label: str


@dataclass(frozen=True)
class Tick:
    at: float
    """x of a day label or y of a speed, in the chart's units."""
    label: str


@dataclass(frozen=True)
class Chart:
    width: int
    height: int
    left: float
    """x of the speed axis (its labels are to the left)."""
    right: float
    """x where the gridlines end."""
    base: float
    """y of 0 m/s (the day labels are below)."""
    bars: list[Bar]
    speeds: list[Tick]
    days: list[Tick]


SPEED_STEPS_MPS = (0.1, 0.2, 0.5, 1.0)
"""Gridline steps of the speed axis: the finest giving at most ``MAX_SPEED_STEPS`` steps to the top."""
MAX_SPEED_STEPS = 5
RIGHT_PAD = 16.0
"""Room right of the last bar for the half of its day label that sticks out."""
MAX_DAY_LABELS = 14
"""More days than this label every second (or n-th) day, the last one always: a label is about 30 units wide."""


def gait_chart(report: ClinicalReport, *, width: int = 600, height: int = 130) -> Chart | None:
    """Bars of the daily median gait speed with their quartile spread, a speed axis and the days (an inline
    SVG: prints sharp); days without a figure (too few bouts) have no bar."""
    spans = [(i, d.day, d.gait.speed) for i, d in enumerate(report.days) if d.gait.speed is not None]
    if not spans:
        return None
    left, top_pad, base = 34.0, 18.0, height - 16.0
    highest = max(q.p75_mps for *_, q in spans) * 1.05
    step = next((s for s in SPEED_STEPS_MPS if math.ceil(highest / s) <= MAX_SPEED_STEPS), SPEED_STEPS_MPS[-1])
    steps = max(1, math.ceil(highest / step))
    scale = (base - top_pad) / (steps * step)
    slot = (width - RIGHT_PAD - left) / len(report.days)
    bars = [
        Bar(
            x=round(left + i * slot + slot * 0.15, 1),
            y=round(base - q.median_mps * scale, 1),
            w=round(slot * 0.7, 1),
            h=round(q.median_mps * scale, 1),
            cx=round(left + i * slot + slot / 2, 1),
            y25=round(base - q.p25_mps * scale, 1),
            y75=round(base - q.p75_mps * scale, 1),
            label=f"{day:%a %d %b}: {q.median_mps:.2f} m/s",
        )
        for i, day, q in spans
    ]
    speeds = [Tick(round(base - k * step * scale, 1), f"{k * step:.1f}") for k in range(steps + 1)]
    n = len(report.days)
    every = math.ceil(n / MAX_DAY_LABELS)
    days = [
        Tick(round(left + i * slot + slot / 2, 1), f"{d.day:%a %d}")
        for i, d in enumerate(report.days)
        if (n - 1 - i) % every == 0
    ]
    return Chart(width, height, left, width - RIGHT_PAD, base, bars, speeds, days)


def walking(seconds: float) -> str:
    """``0 min``, ``2.5 min``, ``48 min``, ``5 h 12 min``."""
    if seconds <= 0:
        return "0 min"
    if seconds < 600:
        return f"{seconds / 60:.1f}".removesuffix(".0") + " min"
    hours, minutes = divmod(round(seconds / 60), 60)
    return f"{minutes} min" if not hours else f"{hours} h {minutes} min"


T = TypeVar("T")


def row_groups(rows: Sequence[T], edge: int = KEEP_ROWS) -> list[tuple[bool, Sequence[T]]]:
    """A table's rows as ``(keep together, rows)`` groups: the first and the last ``edge`` rows each kept on one
    page (a table breaking across pages leaves neither a row or two at a page's foot nor on the next page),
    a table of at most ``2 * edge`` rows whole."""
    if len(rows) <= 2 * edge:
        return [(True, rows)]
    return [(True, rows[:edge]), (False, rows[edge:-edge]), (True, rows[-edge:])]


_ENV.filters["walking"] = walking
_ENV.filters["row_groups"] = row_groups


def html(report: ClinicalReport, *, pdf_href: str | None) -> str:
    """The report's page; ``pdf_href`` links its PDF (None: a file, without the link)."""
    return _ENV.get_template("clinical.html").render(
        r=report,
        gait=report.period_gait,
        chart=gait_chart(report),
        pdf_href=pdf_href,
        min_bout_s=service.MIN_BOUT_S,
        min_bouts=service.MIN_BOUTS,
        min_walking=walking(service.MIN_WALKING_S),
        keep_rows=KEEP_ROWS,
    )


def pdf(page: str, *, chromium: str) -> bytes:
    """``page`` printed to PDF (A4, the page's own margins, no browser header or footer) by headless Chromium."""
    binary = shutil.which(chromium)
    if binary is None:
        raise RendererMissing(f"{chromium} not found: install Chromium or set CAREWATCH_API_CHROMIUM")
    with tempfile.TemporaryDirectory(prefix="carewatch-report-") as tmp:
        source, out = Path(tmp) / "report.html", Path(tmp) / "report.pdf"
        source.write_text(page, encoding="utf-8")
        subprocess.run(
            [
                binary,
                "--headless",
                "--no-sandbox",  # a service account without user namespaces; the page is our own HTML
                "--disable-gpu",
                f"--user-data-dir={tmp}/profile",
                "--no-pdf-header-footer",
                f"--print-to-pdf={out}",
                source.as_uri(),
            ],
            check=True,
            capture_output=True,
            timeout=PDF_TIMEOUT_S,
        )
        return out.read_bytes()
