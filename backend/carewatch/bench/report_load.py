"""``carewatch bench report-load``: what PDF reports cost the nurses' dashboards.

A week of results for ``patients`` patients is seeded (``bench.api.seed_week``) and a real
``carewatch serve`` (``workers`` uvicorn processes, real Chromium, the site's default limits) serves
it.  ``clients`` nurses' dashboards poll the patient list and a patient's 24-hour speed history, each
waiting ``think_s`` between requests (screens that poll, not a closed loop that saturates the server
on its own), for ``seconds`` per phase:

* ``alone``: the dashboards only;
* ``one account at its limit``: and one relative asks for their patient's PDF report as fast as the
  API allows: again as soon as a PDF arrives, after ``Retry-After`` when refused;
* the same with Chromium at the API's own priority (``CAREWATCH_API_RENDER_NICE=0``), what the
  niceness is worth;
* ``limits off, 4 accounts`` (``unbounded``): the server restarted with the rate limits and the
  printer bound lifted, and four relatives asking at once — what the service did before the limits.

Reported per phase: the dashboards' requests, p50 and p99, and p99 of the requests that started
while a PDF request was in flight; the PDFs printed, the 429s and 503s, a PDF's p50 time.
"""

from __future__ import annotations

import asyncio
import os
import random
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from carewatch.bench.api import seed_week, start_server, stop_server
from carewatch.store import migrate
from carewatch.store.db import Database

UNBOUNDED_ACCOUNTS = 4
LIFTED = {
    "CAREWATCH_LIMITS_REPORT_PDF_PER_USER": "1000000",
    "CAREWATCH_LIMITS_REPORT_PDF_PER_PATIENT": "1000000",
    "CAREWATCH_API_RENDER_CONCURRENCY": "16",
    "CAREWATCH_API_RENDER_QUEUE": "100",
}


@dataclass
class Reporter:
    """What one account asking for PDFs got: the spans of its requests (perf_counter s) and the answers."""

    spans: list[tuple[float, float]] = field(default_factory=list)
    pdf_s: list[float] = field(default_factory=list)
    refused: dict[int, int] = field(default_factory=dict)
    errors: int = 0


def ask_for_pdfs(base: str, token: str, path: str, stop_at: float, tally: Reporter) -> None:
    """PDFs of ``path`` as fast as allowed until ``stop_at``: at once after a PDF, after Retry-After after a
    refusal."""
    import httpx

    with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=300) as http:
        while (t0 := time.perf_counter()) < stop_at:
            try:
                r = http.get(path)
            except httpx.HTTPError:
                tally.errors += 1
                continue
            t1 = time.perf_counter()
            tally.spans.append((t0, t1))
            if r.status_code == 200 and r.content.startswith(b"%PDF-"):
                tally.pdf_s.append(t1 - t0)
            elif r.status_code in (429, 503):
                tally.refused[r.status_code] = tally.refused.get(r.status_code, 0) + 1
                time.sleep(max(0.0, min(float(r.headers.get("Retry-After", "1")), stop_at - t1)))
            else:
                tally.errors += 1


async def _screen(
    host: str, port: int, paths: list[str], token: str, think_s: float, stop_at: float, out: list, errors: list
) -> None:
    """One dashboard on a keep-alive connection: a request, ``think_s``, the next; ``out`` gets (start, s)."""
    i = random.randrange(len(paths))
    reader: asyncio.StreamReader | None = None
    writer: asyncio.StreamWriter | None = None
    await asyncio.sleep(random.uniform(0, think_s))  # the screens do not poll in step
    while time.perf_counter() < stop_at:
        if reader is None or writer is None:
            reader, writer = await asyncio.open_connection(host, port)
        path = paths[i % len(paths)]
        i += 1
        request = f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n\r\n".encode()
        t0 = time.perf_counter()
        try:
            writer.write(request)
            await writer.drain()
            head = await reader.readuntil(b"\r\n\r\n")
            length = next(
                (
                    int(line.split(b":", 1)[1])
                    for line in head.split(b"\r\n")
                    if line.lower().startswith(b"content-length:")
                ),
                0,
            )
            await reader.readexactly(length)
        except (OSError, asyncio.IncompleteReadError):
            errors.append(0)
            writer.close()
            reader = writer = None
            continue
        out.append((t0, time.perf_counter() - t0))
        if int(head.split(b" ", 2)[1]) != 200:
            errors.append(int(head.split(b" ", 2)[1]))
        await asyncio.sleep(think_s)
    if writer is not None:
        writer.close()


def _dashboards(port: int, paths: list[str], tokens: list[str], think_s: float, stop_at: float):
    out: list[tuple[float, float]] = []
    errors: list[int] = []

    async def main():
        await asyncio.gather(*(_screen("127.0.0.1", port, paths, t, think_s, stop_at, out, errors) for t in tokens))

    asyncio.run(main())
    return out, errors


def _ms(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(np.array(values) * 1000, q)), 1) if values else None


def _phase(port: int, paths: list[str], nurses: list[str], reporters: list[tuple[str, str]], args: dict) -> dict:
    """The dashboards for ``seconds``, with ``reporters`` (token, report path) asking for PDFs meanwhile."""
    stop_at = time.perf_counter() + args["seconds"]
    tallies = [Reporter() for _ in reporters]
    threads = [
        threading.Thread(target=ask_for_pdfs, args=(f"http://127.0.0.1:{port}", token, path, stop_at, tally))
        for (token, path), tally in zip(reporters, tallies, strict=True)
    ]
    for t in threads:
        t.start()
    seen, errors = _dashboards(port, paths, nurses, args["think_s"], stop_at)
    for t in threads:
        t.join()
    spans = sorted(s for tally in tallies for s in tally.spans)
    during = [lat for start, lat in seen if any(a <= start < b for a, b in spans)]
    pdf_s = [s for tally in tallies for s in tally.pdf_s]
    return {
        "requests": len(seen),
        "errors": len(errors),
        "p50_ms": _ms([lat for _, lat in seen], 50),
        "p99_ms": _ms([lat for _, lat in seen], 99),
        "requests_while_printing": len(during),
        "p99_while_printing_ms": _ms(during, 99),
        "pdfs": len(pdf_s),
        "refused_429": sum(t.refused.get(429, 0) for t in tallies),
        "refused_503": sum(t.refused.get(503, 0) for t in tallies),
        "pdf_errors": sum(t.errors for t in tallies),
        "pdf_p50_s": round(float(np.median(pdf_s)), 2) if pdf_s else None,
    }


def run_report_load_bench(
    *,
    patients: int = 20,
    clients: int = 20,
    think_s: float = 0.5,
    seconds: float = 60.0,
    workers: int = 2,
    chromium: str = "/usr/bin/chromium",
    unbounded: bool = True,
) -> dict:
    """Seed, serve, measure each phase; returns the figures (``markdown`` formats them)."""
    import httpx

    from carewatch.accounts import service
    from carewatch.accounts.settings import AuthSettings
    from carewatch.patients import repository as patients_repo

    tmp = tempfile.TemporaryDirectory(prefix="carewatch-bench-reports-")
    url = f"sqlite:///{Path(tmp.name) / 'bench.sqlite'}"
    migrate.upgrade(url)
    db = Database(url)
    ids = seed_week(db, patients=patients, days=7)
    password = "bench-password-1"
    nurses = [f"bench-nurse-{i}" for i in range(clients)]
    relatives = [f"bench-relative-{i}" for i in range(UNBOUNDED_ACCOUNTS)]
    with db.write() as s:
        for name in nurses:
            service.new_user(s, name, password, "nurse", AuthSettings())
        for i, name in enumerate(relatives):
            user = service.new_user(s, name, password, "relative", AuthSettings())
            patients_repo.link_relative(s, ids[i % len(ids)], user.id, "daughter")
    db.dispose()
    paths = ["/api/v1/patients"] + [f"/api/v1/patients/{pid}/speed?resolution_s=60" for pid in ids]
    report_of = [f"/api/v1/patients/{ids[i % len(ids)]}/report?format=pdf" for i in range(UNBOUNDED_ACCOUNTS)]
    args = {"seconds": seconds, "think_s": think_s}
    out: dict = {
        "patients": patients,
        "clients": clients,
        "think_s": think_s,
        "seconds": seconds,
        "workers": workers,
        "cpus": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "phases": {},
    }
    one, other, many = relatives[:1], relatives[1:2], relatives  # other: one whose minute's uses are not spent
    # (server settings, [(phase, accounts asking for PDFs)]); each server a fresh start on the same data
    servers: list[tuple[dict[str, str], list[tuple[str, list[str]]]]] = [
        ({}, [("alone", []), ("one account at its limit", one)]),
        ({"CAREWATCH_API_RENDER_NICE": "0"}, [("one account at its limit, Chromium not niced", other)]),
    ]
    if unbounded:
        servers.append((LIFTED, [(f"limits off, {UNBOUNDED_ACCOUNTS} accounts", many)]))
    try:
        for extra, phases in servers:
            proc, port = start_server(
                url, tmp.name, workers, {"CAREWATCH_API_CHROMIUM": chromium, **extra}, ready_timeout_s=120
            )
            try:
                tokens = {
                    u: httpx.post(
                        f"http://127.0.0.1:{port}/api/v1/auth/token", json={"username": u, "password": password}
                    ).json()["access_token"]
                    for u in nurses + relatives
                }
                screens = [tokens[u] for u in nurses]
                _dashboards(port, paths, screens, think_s, time.perf_counter() + 3)  # warm up
                for name, accounts in phases:
                    reporters = [(tokens[r], report_of[relatives.index(r)]) for r in accounts]
                    out["phases"][name] = _phase(port, paths, screens, reporters, args)
            finally:
                stop_server(proc, timeout_s=30)
        out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
        return out
    finally:
        tmp.cleanup()


def markdown(figures: dict) -> str:
    lines = [
        f"{figures['clients']} dashboards polling every {figures['think_s']:g} s, {figures['seconds']:g} s per phase, "
        f"{figures['workers']} API processes on {figures['cpus']} CPUs (load average before "
        f"{', '.join(map(str, figures['load_average']))}, after {', '.join(map(str, figures.get('load_average_after', [])))})",
        "",
        "| phase | dashboard requests | p50 ms | p99 ms | p99 while a PDF was asked for (requests) | PDFs | 429 | 503 | PDF p50 s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, p in figures["phases"].items():
        while_printing = (
            "—"
            if p["p99_while_printing_ms"] is None
            else f"{p['p99_while_printing_ms']} ({p['requests_while_printing']})"
        )
        lines.append(
            f"| {name} | {p['requests']} | {p['p50_ms']} | {p['p99_ms']} | {while_printing} | {p['pdfs']} | "
            f"{p['refused_429']} | {p['refused_503']} | {p['pdf_p50_s'] if p['pdf_p50_s'] is not None else '—'} |"
        )
    return "\n".join(lines)
