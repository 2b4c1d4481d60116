"""The clinical report's figures say what stands behind them: the gait speed its bouts (and none below a
minimum), the silent hours only the hours a board was worn; its chart has axes and days; it refuses a period
that has not begun (API and CLI); its PDF puts no lone rows on a page and heads each column as it is aligned."""

from __future__ import annotations

import io
import re
import shutil
from datetime import UTC, date, datetime, timedelta
from html.parser import HTMLParser
from zoneinfo import ZoneInfo

import pytest

from carewatch.cli import main
from carewatch.devices.models import Device
from carewatch.reports import router as reports_router
from tests.support import factories
from tests.support.api import assert_problem, make_user, session_for
from tests.support.browser import ARGS, CHROMIUM
from tests.support.fixtures import FakeClock

V = "/api/v1"
ZONE = "Europe/Berlin"
D = date(2026, 12, 23)
NOW = datetime(2026, 12, 23, 12, 0, tzinfo=ZoneInfo(ZONE))


def local(day: date, hh: int, mm: int = 0) -> datetime:
    return datetime(day.year, day.month, day.day, hh, mm, tzinfo=ZoneInfo(ZONE))


@pytest.fixture
def ward(client, db, monkeypatch):
    """A nurse's headers, the report clock at NOW, and a maker of patients with a board."""
    monkeypatch.setattr(reports_router, "utcnow", FakeClock(NOW.astimezone(UTC)))
    headers = session_for(db, make_user(db, "nurse", "nurse"))

    def patient(name: str = "Ada Lovelace", *, registered: datetime, worn_since: datetime) -> tuple[int, int]:
        pid = factories.patient(db, name, timezone=ZONE)
        device = factories.board(db, worn_by=pid, since=worn_since)
        with db.write() as s:
            s.get(Device, device).created_at = registered
        return pid, device

    return headers, patient


def report(client, headers, pid: int, **params) -> str:
    r = client.get(f"{V}/patients/{pid}/report", headers=headers, params=params)
    assert r.status_code == 200, r.text
    return r.text


class _Rows(HTMLParser):
    """The text of each table row of the summary, by its first cell; and the chart's text labels."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[list[str]] = []
        self.labels: list[str] = []
        self._cell: list[str] | None = None
        self._in_svg_text = False

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "text":
            self._in_svg_text = True
            self.labels.append("")

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self.rows[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "text":
            self._in_svg_text = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_svg_text:
            self.labels[-1] += data


def parsed(page: str) -> _Rows:
    p = _Rows()
    p.feed(page)
    return p


def summary(page: str, label: str) -> str:
    return next(r[1] for r in parsed(page).rows if r and r[0].startswith(label))


def test_the_gait_speed_says_how_many_bouts_and_is_not_given_from_too_few(client, db, ward):
    headers, patient = ward
    pid, device = patient(registered=local(D - timedelta(days=10), 9), worn_since=local(D - timedelta(days=10), 9))
    # The figure: one 6-second bout at 0.29 m/s (pattern confidence 57 %) made the headline.
    factories.analysed(
        db, pid, device_id=device, start_at=local(D, 8), end_at=local(D, 9), timezone=ZONE,
        bouts=[(local(D, 8, 5), 6.0, 0.29)],
    )  # fmt: skip
    page = report(client, headers, pid)
    gait = summary(page, "Gait speed")
    assert "0.29" not in gait and "m/s" not in gait, gait
    assert gait == (
        "not given: 0 walking bouts of 10 s or longer, 0 min of walking (a figure needs 5 bouts and 2 min; "
        "1 shorter bout left out)"
    )
    day = next(r for r in parsed(page).rows if r and r[0] == f"{D:%a %d %b}")
    assert "0.29" not in day[5] and day[6] == "0"
    # Five bouts of 30 s: enough for a figure, and it says what stands behind it.
    factories.analysed(
        db, pid, device_id=device, start_at=local(D, 9), end_at=local(D, 10), timezone=ZONE,
        bouts=[(local(D, 9, 5 * k), 30.0, v) for k, v in enumerate((0.6, 0.65, 0.7, 0.75, 0.8))],
    )  # fmt: skip
    page = report(client, headers, pid)
    assert summary(page, "Gait speed") == (
        "0.70 m/s (0.65–0.75) from 5 walking bouts of 10 s or longer, 2.5 min of walking (1 shorter bout left out)"
    )
    day = next(r for r in parsed(page).rows if r and r[0] == f"{D:%a %d %b}")
    assert day[5:] == ["0.70 (0.65–0.75)", "5"]


def test_silent_hours_count_only_the_hours_a_board_was_worn(client, db, ward):
    headers, patient = ward
    # Registered and given to the patient 15 minutes ago: not "silent or off 167 h".
    new, _ = patient("New Board", registered=NOW - timedelta(minutes=15), worn_since=NOW - timedelta(minutes=15))
    assert summary(report(client, headers, new), "Observed") == (
        "0.0 h of the 0.2 h a board was worn; silent or off 0.2 h"
    )
    # Worn (back-dated) since ten days, registered three days ago, two hours of data since.
    old, device = patient("Old Board", registered=NOW - timedelta(days=3), worn_since=NOW - timedelta(days=10))
    factories.analysed(db, old, device_id=device, start_at=local(D, 8), end_at=local(D, 10), timezone=ZONE)
    assert summary(report(client, headers, old), "Observed") == (
        "2.0 h of the 72.0 h a board was worn; silent or off 70.0 h"
    )
    nobody = factories.patient(db, "No Board", timezone=ZONE)
    assert summary(report(client, headers, nobody), "Observed") == "no board was worn in this period"


def test_the_gait_chart_has_a_speed_axis_and_the_days(client, db, ward):
    headers, patient = ward
    pid, device = patient(registered=local(D - timedelta(days=10), 9), worn_since=local(D - timedelta(days=10), 9))
    for back in (0, 2):
        day = D - timedelta(days=back)
        factories.analysed(
            db, pid, device_id=device, start_at=local(day, 9), end_at=local(day, 10), timezone=ZONE,
            bouts=[(local(day, 9, 5 * k), 30.0, 0.5 + 0.1 * k) for k in range(6)],
        )  # fmt: skip
    labels = parsed(report(client, headers, pid)).labels
    assert "speed, m/s" in labels
    assert {"0.0", "1.0"} <= set(labels), labels  # the bouts go up to 1.0 m/s
    days = [f"{D - timedelta(days=back):%a %d}" for back in range(6, -1, -1)]
    assert [x for x in labels if re.fullmatch(r"\w{3} \d\d", x)] == days


def test_a_period_that_has_not_begun_is_refused(client, db, ward, capsys, tmp_path):
    headers, patient = ward
    pid, _ = patient(registered=local(D, 9), worn_since=local(D, 9))
    for params, field in (
        ({"from": "2030-01-01", "to": "2030-01-07"}, "from"),
        ({"from": "2030-01-01"}, "from"),
        ({"from": f"{D}", "to": "2030-01-07"}, "to"),
        ({"to": f"{D + timedelta(days=1)}"}, "to"),
    ):
        body = assert_problem(client.get(f"{V}/patients/{pid}/report", headers=headers, params=params), 422)
        assert body["errors"][0]["loc"] == [field] and "after the patient's today" in body["detail"], body
    assert report(client, headers, pid, **{"from": f"{D - timedelta(days=3)}", "to": f"{D}"})  # today is fine
    out = tmp_path / "report.html"
    argv = ["report", "--patient", str(pid), "--database", db.url, "--out", str(out), "--format", "html"]
    assert main([*argv, "--from", "2030-01-01", "--to", "2030-01-07"]) == 2
    err = capsys.readouterr().err
    assert "field 'from'" in err and "after the patient's today" in err and "Traceback" not in err, err
    assert not out.exists()
    assert main([*argv, "--from", "2026-13-01"]) == 2
    assert "field '--from'" in capsys.readouterr().err
    past = datetime.now(UTC).date() - timedelta(days=20)  # the command's clock is the real one
    assert main([*argv, "--from", f"{past}", "--to", f"{past + timedelta(days=6)}"]) == 0
    assert "Ada Lovelace" in out.read_text() and str(out) in capsys.readouterr().out


# --- the printed page ---------------------------------------------------------------------------------------

DAY_ROW = re.compile(
    r"\b(?:Mon|Tue|Wed|Thu|Fri|Sat|Sun)\s+\d\d\s+(?:Jan|Feb|Mar|Apr|May|Jun|Jul|Aug|Sep|Oct|Nov|Dec)\b"
)


def _pages(pdf: bytes) -> list[str]:
    import pypdf

    return [p.extract_text() for p in pypdf.PdfReader(io.BytesIO(pdf)).pages]


def _rows_per_page(pages: list[str]) -> list[tuple[int, int]]:
    """(day rows, alert rows) on each page: an alert's "When" is a day with a time."""
    out = []
    for text in pages:
        alerts = len(re.findall(DAY_ROW.pattern + r"\s+\d\d:\d\d", text))
        out.append((len(DAY_ROW.findall(text)) - alerts, alerts))
    return out


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_the_pdf_puts_no_lone_rows_on_a_page(client, db, ward):
    headers, patient = ward
    pid, device = patient(registered=local(D - timedelta(days=40), 9), worn_since=local(D - timedelta(days=40), 9))
    factories.analysed(db, pid, device_id=device, start_at=local(D, 8), end_at=local(D, 11), timezone=ZONE)
    alerts = 0
    for want, days, most_pages in ((1, 7, 1), (1, 28, 3), (4, 7, 1), (15, 14, 3)):
        while alerts < want:
            factories.alert(db, pid, start_at=local(D, 8) + timedelta(minutes=7 * alerts))
            alerts += 1
        r = client.get(
            f"{V}/patients/{pid}/report",
            headers=headers,
            params={"from": f"{D - timedelta(days=days - 1)}", "to": f"{D}", "format": "pdf"},
        )
        assert r.status_code == 200 and r.content.startswith(b"%PDF-"), r.text[:300]
        rows = _rows_per_page(_pages(r.content))
        assert sum(d for d, _ in rows) == days and sum(a for _, a in rows) == want, rows
        assert len(rows) <= most_pages, (want, days, rows)  # a week with a few alerts is one page
        for page, (d, a) in enumerate(rows):
            assert page == 0 or d + a >= 3, (want, days, rows)  # no page holds just a row or two


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_each_column_is_headed_as_its_cells_are_aligned(client, db, ward):
    from playwright import sync_api as playwright

    headers, patient = ward
    pid, device = patient(registered=local(D - timedelta(days=10), 9), worn_since=local(D - timedelta(days=10), 9))
    factories.analysed(db, pid, device_id=device, start_at=local(D, 8), end_at=local(D, 9), timezone=ZONE)
    factories.alert(db, pid, start_at=local(D, 8, 30))
    page_html = report(client, headers, pid)
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 794, "height": 1123})  # A4 at 96 dpi
            page.set_content(page_html)
            page.emulate_media(media="print")
            mismatches = page.evaluate(
                """() => [...document.querySelectorAll("table:not(.summary)")].flatMap(t => {
                    const heads = [...t.querySelectorAll("thead th")];
                    return [...t.querySelectorAll("tbody tr")].flatMap(tr => [...tr.children].flatMap((td, i) => {
                        const want = getComputedStyle(heads[i]).textAlign, got = getComputedStyle(td).textAlign;
                        return want === got ? [] : [`${heads[i].textContent}: header ${want}, cell ${got}`];
                    }));
                })"""
            )
            wrapped = page.evaluate(
                """() => [...document.querySelectorAll("table:not(.summary) td:first-child")]
                    .filter(td => td.getClientRects()[0].height > 1.6 * parseFloat(getComputedStyle(td).lineHeight)
                                  + parseFloat(getComputedStyle(td).paddingTop) * 2)
                    .map(td => td.textContent)"""
            )
        finally:
            browser.close()
    assert sorted(set(mismatches)) == [], mismatches
    assert wrapped == [], wrapped  # "Sat 19 / Dec" on two lines doubled every row's height
