"""The clinical report as an HTML page that prints to clean A4 pages, and as a PDF of the same page.

Jinja2 renders the page (autoescaped: names are typed by people).  The PDF is
headless Chromium's own print-to-PDF of that page: the same engine the staff's
browsers use, so the PDF is what they would print, and no second layout engine
(WeasyPrint would need Pango and its own CSS subset).

Chromium is isolated as docs/deployment.md says: its own sandbox (namespaces
and seccomp-bpf) unless ``chromium_sandbox`` is off, an unprivileged account
when the API runs as root, an environment of its own (none of the service's
secrets), a fresh profile in a private directory, no network for the page, a lower
CPU priority than the API's, a process group killed with its children when
a render overruns.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from jinja2 import Environment, PackageLoader, select_autoescape

from carewatch.api.settings import ApiSettings
from carewatch.reports import service
from carewatch.reports.service import ClinicalReport

_ENV = Environment(loader=PackageLoader("carewatch.reports"), autoescape=select_autoescape(["html"]))
log = logging.getLogger("carewatch.reports")
KEEP_ROWS = 3
"""Rows of a table kept together at its start and at its end when it breaks across pages."""


class RendererMissing(RuntimeError):
    """No Chromium to print the PDF with."""


class RenderFailed(RuntimeError):
    """Chromium did not print the PDF (it failed, or took longer than the timeout); the log has its output."""


@dataclass(frozen=True)
class Renderer:
    """How Chromium prints: which binary, in its sandbox or not, as whom when the API runs as root, how long."""

    chromium: str = "chromium"
    sandbox: bool = True
    user: str = "nobody"
    timeout_s: float = 60.0
    nice: int = 10

    @classmethod
    def of(cls, api: ApiSettings) -> Renderer:
        return cls(api.chromium, api.chromium_sandbox, api.chromium_user, api.render_timeout_s, api.render_nice)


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


def _account(renderer: Renderer) -> pwd.struct_passwd | None:
    """The account Chromium runs as: ``renderer.user`` when this process is root (Chromium will not sandbox
    itself as root, and root need not print a page), else this process's own (None)."""
    if os.geteuid() != 0:
        return None
    try:
        return pwd.getpwnam(renderer.user)
    except KeyError:
        raise RendererMissing(
            f"no account {renderer.user!r} to run Chromium as: set CAREWATCH_API_CHROMIUM_USER"
        ) from None


def command(binary: str, tmp: Path, *, sandbox: bool) -> list[str]:
    """Chromium's arguments: print ``tmp/report.html`` to ``tmp/report.pdf`` with a profile in ``tmp``."""
    return [
        binary,
        "--headless",
        *([] if sandbox else ["--no-sandbox"]),
        "--disable-gpu",
        f"--user-data-dir={tmp}/profile",
        "--no-pdf-header-footer",
        "--no-first-run",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-sync",
        "--proxy-server=127.0.0.1:9",  # the page is our own HTML: nothing to fetch, and nowhere to fetch it from
        "--host-resolver-rules=MAP * ~NOTFOUND",
        f"--print-to-pdf={tmp}/report.pdf",
        (tmp / "report.html").as_uri(),
    ]


def _kill_group(pgid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)


def pdf(page: str, *, renderer: Renderer) -> bytes:
    """``page`` printed to PDF (A4, the page's own margins, no browser header or footer) by headless Chromium;
    :class:`RendererMissing` without one, :class:`RenderFailed` when it fails or overruns ``timeout_s``."""
    binary = shutil.which(renderer.chromium)
    if binary is None:
        raise RendererMissing(f"{renderer.chromium} not found: install Chromium or set CAREWATCH_API_CHROMIUM")
    account = _account(renderer)
    with tempfile.TemporaryDirectory(prefix="carewatch-report-") as name:
        tmp = Path(name)
        (tmp / "report.html").write_text(page, encoding="utf-8")
        if account is not None:
            os.chown(tmp, account.pw_uid, account.pw_gid)
        env = {"HOME": str(tmp), "TMPDIR": str(tmp), "PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LANG": "C.UTF-8"}
        niced = [nice, "-n", str(renderer.nice)] if renderer.nice and (nice := shutil.which("nice")) else []
        proc = subprocess.Popen(
            [*niced, *command(binary, tmp, sandbox=renderer.sandbox)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=tmp,
            start_new_session=True,  # its own process group: a render that overruns is killed with its children
            user=account.pw_uid if account else None,
            group=account.pw_gid if account else None,
            extra_groups=[] if account else None,
        )
        try:
            output, _ = proc.communicate(timeout=renderer.timeout_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc.pid)
            proc.communicate()
            raise RenderFailed(f"the PDF took longer than {renderer.timeout_s:g} s and was abandoned") from None
        finally:
            _kill_group(proc.pid)  # helpers that outlive the browser
        out = tmp / "report.pdf"
        if proc.returncode != 0 or not out.exists():
            log.warning("chromium exited %s: %s", proc.returncode, output.decode(errors="replace")[-2000:])
            raise RenderFailed(f"Chromium could not print the report (exit code {proc.returncode}); see the server log")
        return out.read_bytes()
