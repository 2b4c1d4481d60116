"""PDF rendering against a real uvicorn and real Chromium (issue 24, "PDF rendering").

Any user may start a render, and a render is seconds of Chromium.  So: PDFs and test deliveries are
rate-limited per account and per patient (429 problem with ``Retry-After``, counted in the database so
that every API process counts the same uses); one process prints at most ``render_concurrency`` PDFs at
once and keeps at most ``render_queue`` waiting (503 beyond), one per account; Chromium runs in its own
sandbox, as an unprivileged account when the API is root, with none of the service's environment.

Chromium is ``/usr/bin/chromium`` behind a probe script (``CAREWATCH_API_CHROMIUM``) that logs each
start and end, the account, the arguments and the environment, and holds each render until a gate file
exists: the tests count renders and 429s, never time them.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from carewatch.webhooks.models import WebhookDelivery
from tests.support.api import assert_problem, make_user, session_for
from tests.support.worker import wait_for

CHROMIUM = "/usr/bin/chromium"
PROBE = """#!/bin/sh
dir=$(dirname "$0")
echo "start $$ uid=$(id -u) nice=$(awk '{{print $19}}' /proc/$$/stat)" >> "$dir/log"
echo "$@" > "$dir/args.$$"
env > "$dir/env.$$"
i=0
while [ ! -e "$dir/gate" ] && [ $i -lt 6000 ]; do sleep 0.05; i=$((i+1)); done
{chromium} "$@"
code=$?
echo "end $$" >> "$dir/log"
exit $code
"""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed"),
]


@dataclass
class Probe:
    """The probe's directory (under /tmp: Chromium may run as ``nobody``, who cannot enter pytest's)."""

    dir: Path

    @property
    def script(self) -> Path:
        return self.dir / "chromium"

    def open_gate(self) -> None:
        (self.dir / "gate").touch()

    def events(self) -> list[str]:
        log = self.dir / "log"
        return log.read_text().splitlines() if log.exists() else []

    def started(self) -> int:
        return sum(1 for e in self.events() if e.startswith("start "))

    def most_at_once(self) -> int:
        running = most = 0
        for e in self.events():
            running += 1 if e.startswith("start ") else -1
            most = max(most, running)
        return most

    def files(self, prefix: str) -> list[str]:
        return [p.read_text() for p in sorted(self.dir.glob(f"{prefix}.*"))]


@pytest.fixture
def probe():
    path = Path(tempfile.mkdtemp(prefix="carewatch-probe-"))
    path.chmod(0o777)  # the probe runs as Chromium's account and writes here
    found = Probe(path)
    found.script.write_text(PROBE.format(chromium=CHROMIUM))
    found.script.chmod(stat.S_IRWXU | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
    yield found
    found.open_gate()  # what still waits prints and ends
    shutil.rmtree(path, ignore_errors=True)


@pytest.fixture
def printing(probe, monkeypatch):
    """The server's settings (read when ``site`` starts it): the probe as Chromium, one printer, three waiting."""
    monkeypatch.setenv("CAREWATCH_API_CHROMIUM", str(probe.script))
    monkeypatch.setenv("CAREWATCH_API_RENDER_CONCURRENCY", "1")
    monkeypatch.setenv("CAREWATCH_API_RENDER_QUEUE", "3")
    # generous: four renders in a row on a loaded two-core machine; the test never waits for it to pass
    monkeypatch.setenv("CAREWATCH_API_RENDER_TIMEOUT_S", "300")
    monkeypatch.setenv("CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS", "true")
    return probe


@pytest.fixture
def printing_site(printing, site):
    return site


@pytest.fixture
def short_renders(monkeypatch):
    monkeypatch.setenv("CAREWATCH_API_RENDER_TIMEOUT_S", "3")  # the gate stays shut: any limit is overrun


@pytest.fixture
def impatient_site(printing, short_renders, site):
    return site


@pytest.fixture
def tight_limits(monkeypatch):
    """Two PDFs and two test messages per account, three per patient, in the minute."""
    for kind in ("REPORT_PDF", "WEBHOOK_TEST"):
        monkeypatch.setenv(f"CAREWATCH_LIMITS_{kind}_PER_USER", "2")
        monkeypatch.setenv(f"CAREWATCH_LIMITS_{kind}_PER_PATIENT", "3")


@pytest.fixture
def limited_site(tight_limits, printing, site):
    return site


def _pdf(site, headers: dict, patient: int) -> httpx.Response:
    return site.http.get(f"/api/v1/patients/{patient}/report", headers=headers, params={"format": "pdf"}, timeout=600)


def _renders(site) -> dict[str, float]:
    text = site.http.get("/metrics", headers=site.h["admin"]).text
    found = dict(re.findall(r'^carewatch_report_renders\{state="(\w+)"\} (\S+)$', text, re.M))
    peak = re.search(r"^carewatch_report_renders_peak (\S+)$", text, re.M)
    return {**{k: float(v) for k, v in found.items()}, "peak": float(peak.group(1)) if peak else -1.0}


def _in_threads(calls) -> tuple[list[threading.Thread], list]:
    answers: list = [None] * len(calls)

    def run(i, call):
        answers[i] = call()

    threads = [threading.Thread(target=run, args=(i, c), daemon=True) for i, c in enumerate(calls)]
    for t in threads:
        t.start()
    return threads, answers


def test_one_printer_at_a_time_a_short_line_and_one_pdf_per_account(printing_site, printing):
    site, probe = printing_site, printing
    nurses = [session_for(site.db, make_user(site.db, f"printer-nurse-{i}", "nurse")) for i in range(5)]
    threads, answers = _in_threads([lambda h=h: _pdf(site, h, site.p1) for h in nurses[:4]])

    # the first render is held at the gate; the other three wait for the printer, not for Chromium
    def held() -> bool:
        state = _renders(site)
        return state.get("waiting") == 3 and state.get("running") == 1 and probe.started() >= 1

    wait_for(held, 120, 0.1)
    assert probe.started() == 1
    assert_problem(_pdf(site, nurses[4], site.p1), 503)  # the line is full
    busy = _pdf(site, nurses[4], site.p2)
    assert busy.status_code == 503 and int(busy.headers["Retry-After"]) > 0
    again = _pdf(site, nurses[0], site.p2)  # an account with a PDF printing or waiting asks for another
    assert_problem(again, 429)
    assert int(again.headers["Retry-After"]) == again.json()["retry_after_s"] > 0
    assert probe.started() == 1
    assert site.http.get(f"/api/v1/patients/{site.p1}/report", headers=nurses[4]).status_code == 200  # HTML
    probe.open_gate()
    for t in threads:
        t.join(600)
    assert [a.status_code for a in answers] == [200] * 4, [a.text[:200] for a in answers]
    assert all(a.content.startswith(b"%PDF-") for a in answers)
    assert probe.started() == 4 and probe.most_at_once() == 1
    assert _renders(site) == {"running": 0.0, "waiting": 0.0, "peak": 1.0}


def test_pdfs_are_rate_limited_per_account_and_per_patient(limited_site, printing):
    site, probe = limited_site, printing
    probe.open_gate()
    nurse, admin = site.h["nurse"], site.h["admin"]
    answers = [_pdf(site, nurse, site.p1) for _ in range(3)]
    assert [a.status_code for a in answers] == [200, 200, 429]
    refused = assert_problem(answers[-1], 429)
    assert "PDF reports from your account" in refused["detail"]
    assert 1 <= int(answers[-1].headers["Retry-After"]) == refused["retry_after_s"] <= 60
    assert site.http.get(f"/api/v1/patients/{site.p1}/report", headers=nurse).status_code == 200  # HTML: free
    assert _pdf(site, site.h["rel1"], site.p1).status_code == 200  # another account: the patient's third
    spent = _pdf(site, admin, site.p1)
    assert spent.status_code == 429 and "PDF reports of this patient" in spent.json()["detail"]
    assert _pdf(site, admin, site.p2).status_code == 200  # another patient
    assert probe.started() == 4  # a refused PDF starts no Chromium


def test_test_deliveries_are_rate_limited_per_account_and_per_patient(limited_site):
    site = limited_site
    hook = "http://127.0.0.1:9/hook"
    sub = site.http.post(f"/api/v1/patients/{site.p1}/webhooks", headers=site.h["rel1"], json={"url": hook})
    assert sub.status_code == 201, sub.text
    test_url = f"/api/v1/webhooks/{sub.json()['id']}/test"
    # eight at once from one account: the limit is counted under a lock, so exactly two pass
    threads, answers = _in_threads([lambda: site.http.post(test_url, headers=site.h["rel1"]) for _ in range(8)])
    for t in threads:
        t.join(120)
    codes = sorted(a.status_code for a in answers)
    assert codes == [202] * 2 + [429] * 6, [a.text for a in answers]
    refused = next(a for a in answers if a.status_code == 429)
    assert int(refused.headers["Retry-After"]) == refused.json()["retry_after_s"] >= 1
    assert "test messages from your account" in refused.json()["detail"]
    admin = [site.http.post(test_url, headers=site.h["admin"]) for _ in range(2)]  # the patient's third, fourth
    assert [a.status_code for a in admin] == [202, 429]
    assert "test messages of this patient" in admin[-1].json()["detail"]
    with site.db.session() as s:
        assert s.scalar(select(func.count()).select_from(WebhookDelivery)) == 3  # none queued for a refusal


def _probes_alive(probe: Probe) -> list[str]:
    alive = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and str(probe.dir) in (proc / "cmdline").read_bytes().decode(errors="replace"):
                alive.append(proc.name)
        except OSError:  # gone meanwhile
            continue
    return alive


def test_a_render_that_overruns_is_killed_with_its_process_group(impatient_site, printing):
    site, probe = impatient_site, printing
    r = _pdf(site, site.h["nurse"], site.p1)
    assert "longer than 3 s" in assert_problem(r, 503)["detail"]
    assert probe.started() == 1
    wait_for(lambda: not _probes_alive(probe), 30, 0.1)  # the gated script was killed, not left waiting
    assert _renders(site)["running"] == 0.0


def test_chromium_prints_sandboxed_unprivileged_niced_and_without_the_services_secrets(printing_site, printing):
    site, probe = printing_site, printing
    probe.open_gate()
    r = _pdf(site, site.h["rel1"], site.p1)
    assert r.status_code == 200 and r.content.startswith(b"%PDF-"), r.text[:300]
    (start,) = [e for e in probe.events() if e.startswith("start ")]
    (args,) = probe.files("args")
    (env,) = probe.files("env")
    assert "--no-sandbox" not in args.split()
    if os.geteuid() == 0:  # Chromium never runs as root (it would refuse its sandbox)
        assert " uid=0 " not in start
    assert start.endswith(" nice=10")  # below the API's priority: the dashboards' requests come first
    names = {line.split("=", 1)[0] for line in env.splitlines() if "=" in line}
    assert not {"CAREWATCH_SECRET_KEY", "DATABASE_URL", "CAREWATCH_DATA_DIR"} & names, names
