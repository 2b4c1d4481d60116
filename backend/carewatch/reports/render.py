"""The clinical report as an HTML page that prints to clean A4 pages, and as a PDF of the same page.

Jinja2 renders the page (autoescaped: names are typed by people).  The PDF is
headless Chromium's own print-to-PDF of that page: the same engine the staff's
browsers use, so the PDF is what they would print, and no second layout engine
(WeasyPrint would need Pango and its own CSS subset).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from jinja2 import Environment, PackageLoader, select_autoescape

from carewatch.reports.service import ClinicalReport

_ENV = Environment(loader=PackageLoader("carewatch.reports"), autoescape=select_autoescape(["html"]))
PDF_TIMEOUT_S = 60.0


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
class Chart:
    width: int
    height: int
    top: float
    bars: list[Bar]


def gait_chart(report: ClinicalReport, *, width: int = 600, height: int = 120) -> Chart | None:
    """Bars of the daily median gait speed with their quartile spread (an inline SVG: prints sharp)."""
    if not any(d.gait for d in report.days):
        return None
    top = max(d.gait.p75_mps for d in report.days if d.gait) * 1.1
    step = width / len(report.days)
    scale = (height - 14) / top
    bars = []
    for i, d in enumerate(report.days):
        if d.gait is None:
            continue
        h = d.gait.median_mps * scale
        bars.append(
            Bar(
                x=round(i * step + step * 0.15, 1),
                y=round(height - h, 1),
                w=round(step * 0.7, 1),
                h=round(h, 1),
                cx=round(i * step + step / 2, 1),
                y25=round(height - d.gait.p25_mps * scale, 1),
                y75=round(height - d.gait.p75_mps * scale, 1),
                label=f"{d.day:%a %d %b}: {d.gait.median_mps:.2f} m/s",
            )
        )
    return Chart(width, height, top, bars)


def html(report: ClinicalReport, *, pdf_href: str) -> str:
    return _ENV.get_template("clinical.html").render(
        r=report, gait=report.period_gait, chart=gait_chart(report), pdf_href=pdf_href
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
