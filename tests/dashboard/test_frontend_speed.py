"""What the dashboard's speed-ups must not change (issue 23's measured targets; the times are
`carewatch bench dashboard`'s, never asserted here).

- ``wallTime`` formats a chart's instants from one zone offset per quarter hour instead of one
  ``Intl`` call per instant: in real Chromium it agrees with ``Intl``'s own wall clock for every
  instant tried around the DST changes of zones with whole-, half- and quarter-hour offsets and
  half-hour DST (Lord Howe);
- ``index.html`` preloads exactly the modules ``app.js`` imports, so none is fetched one level of
  the import tree after another and none is preloaded that the shell does not use.
"""

from __future__ import annotations

import os
import re
from importlib.resources import files
from pathlib import Path

import pytest

from tests.support.browser import CHROMIUM

FRONTEND = Path(str(files("carewatch") / "frontend"))
IMPORT = re.compile(r"""^\s*import\s[^;]*?from\s+"(\.{1,2}/[^"]+)";""", re.M | re.S)

ZONES = ["Europe/Berlin", "America/New_York", "Australia/Lord_Howe", "Asia/Kathmandu", "America/St_Johns", "UTC"]
# Every 7 minutes 13 seconds through each DST change of 2026 (and 1 January), 6 hours either side: instants
# on and off the quarter-hour grid, before, at and after each change.
AGREES = """async zones => {
  const { wallTime } = await import("/js/zone.js");
  const wrong = [];
  for (const tz of zones) {
    const f = new Intl.DateTimeFormat("en-CA", { timeZone: tz, hourCycle: "h23", year: "numeric", month: "2-digit",
      day: "2-digit", hour: "2-digit", minute: "2-digit", second: "2-digit" });
    const intl = ms => { const p = {}; for (const { type, value } of f.formatToParts(new Date(ms))) p[type] = value;
      return `${p.year}-${p.month}-${p.day} ${p.hour}:${p.minute}:${p.second}`; };
    const changes = [Date.UTC(2026, 0, 1)];
    for (let t = Date.UTC(2026, 0, 1), before = intl(t); t < Date.UTC(2027, 0, 1); t += 3600000) {
      const off = Date.parse(intl(t).replace(" ", "T") + "Z") - t, next = Date.parse(intl(t + 3600000).replace(" ", "T") + "Z") - t - 3600000;
      if (off !== next) changes.push(t);
    }
    let n = 0;
    for (const c of changes) {
      for (let t = c - 6 * 3600000; t < c + 6 * 3600000; t += 433000) {
        n += 1;
        if (wallTime(t, tz) !== intl(t)) wrong.push(`${tz} ${new Date(t).toISOString()}: ${wallTime(t, tz)} != ${intl(t)}`);
      }
    }
    wrong.push(`#${tz}: ${changes.length - 1} changes, ${n} instants`);
  }
  return wrong;
}"""


def _imports(module: Path, seen: set[Path]) -> set[Path]:
    for rel in IMPORT.findall(module.read_text(encoding="utf-8")):
        target = (module.parent / rel).resolve()
        if target not in seen:
            seen.add(target)
            _imports(target, seen)
    return seen


def test_the_shell_preloads_exactly_what_app_js_imports():
    app = FRONTEND / "js" / "app.js"
    wanted = {p.relative_to(FRONTEND.resolve()).as_posix() for p in _imports(app.resolve(), set())}
    html = (FRONTEND / "index.html").read_text(encoding="utf-8")
    preloaded = {h.lstrip("/") for h in re.findall(r'<link rel="modulepreload" href="([^"]+)">', html)}
    assert "js/api.js" in wanted and "js/live.js" in wanted  # the walk follows imports of imports
    assert preloaded == wanted, f"missing: {sorted(wanted - preloaded)}, not imported: {sorted(preloaded - wanted)}"


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian's chromium is not installed (.ci/run installs it)")
def test_chart_wall_clock_agrees_with_intl_around_every_dst_change(live_server, browser):
    page = browser.new_page()
    try:
        page.goto(live_server.url + "/")
        page.wait_for_selector("#username")
        found = page.evaluate(AGREES, ZONES)
    finally:
        page.close()
    counts = [line for line in found if line.startswith("#")]
    wrong = [line for line in found if not line.startswith("#")]
    assert not wrong, wrong[:10]
    assert len(counts) == len(ZONES)
    for line in counts:  # each zone with DST had its two 2026 changes tried; UTC and Kathmandu none
        zone = line[1:].split(":")[0]
        expected = 0 if zone in ("UTC", "Asia/Kathmandu") else 2
        assert f": {expected} changes" in line, line
