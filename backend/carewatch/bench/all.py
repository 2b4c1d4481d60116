"""``carewatch bench all``: every benchmark, one markdown table (docs/benchmarks.md)."""

from __future__ import annotations

import os
import platform
import sys
from datetime import UTC, datetime

PARTS = ("pipeline", "ingest", "worker", "api")


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    memory_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return (
        f"{os.cpu_count()} cores ({cpu}), {memory_gib:.0f} GiB, Python {platform.python_version()}, {platform.system()}"
    )


def run_all(parts=PARTS, postgres_url: str = "postgresql://postgres@127.0.0.1:5432/postgres", progress=None) -> dict:
    """Run the chosen parts; returns the raw figures of each."""
    progress = progress or (lambda message: print(message, file=sys.stderr, flush=True))
    figures: dict = {"machine": _machine(), "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}
    if "pipeline" in parts:
        from carewatch.bench.speed import run_speed_bench

        figures["pipeline"] = run_speed_bench((1.0, 24.0), progress=progress)
    if "ingest" in parts:
        from carewatch.bench.ingest import run_ingest_bench

        progress("ingest …")
        figures["ingest"] = run_ingest_bench(postgres_url=postgres_url)
    if "worker" in parts:
        from carewatch.bench.worker import run_worker_bench

        progress("worker …")
        figures["worker"] = run_worker_bench(database_url=postgres_url)
    if "api" in parts:
        from carewatch.bench.api import run_api_bench

        progress("api …")
        figures["api"] = run_api_bench()
    return figures


def summary_markdown(figures: dict) -> str:
    """One table: figure, value, target."""
    rows = []
    for row in figures.get("pipeline", []):
        rows.append(
            (
                f"pipeline, {row['hours']:g} h of 162 Hz two-sensor data",
                f"{row['seconds']:.2f} s = {row['x_real_time']:,.0f} × real time, peak {row['peak_rss_mib']:.0f} MiB",
                "24 h ≥ 20,000 × (≤ 4.3 s), ≤ 1 GB" if row["hours"] >= 24 else "",
            )
        )
    ingest = figures.get("ingest", {}).get("paths", {})
    for path, r in ingest.items():
        rows.append(
            (
                f"ingest {path}",
                f"{r['frames_per_s']:,.0f} frames/s, {r.get('storage_bytes_per_frame', float('nan')):.2f} bytes/frame stored",
                "≥ 300,000 frames/s, ≤ 4 bytes/frame",
            )
        )
    worker = figures.get("worker")
    if worker:
        from carewatch.bench.worker import residents_per_core

        w = worker["per_window"]
        rows.append(
            ("worker, 10-minute window (read + analyse + write), median", f"{w['median_s'] * 1000:.1f} ms", "≤ 50 ms")
        )
        for t in worker["throughput"]:
            rows.append(
                (
                    f"worker windows/s, {t['workers']} process{'es' if t['workers'] > 1 else ''} on PostgreSQL",
                    f"{t['windows_per_s']:.1f}",
                    "",
                )
            )
        for level in worker.get("slipper", []):
            rows.append(
                (
                    f"worker, slipper board (IMU) walking {level['walking']['mean']:.0%}, 10-minute window, median",
                    f"{level['median_s'] * 1000:.1f} ms, {level['cpu_median_s'] * 1000:.1f} ms worker CPU: "
                    f"{residents_per_core(level):,.0f} residents per worker core",
                    "",
                )
            )
        if worker.get("fall_to_webhook"):
            f = worker["fall_to_webhook"]
            rows.append(
                (
                    "fall frames ingested → webhook received, median / worst",
                    f"{f['median_s']:.2f} / {f['max_s']:.2f} s",
                    "≤ 5 s",
                )
            )
    api = figures.get("api")
    if api:
        configurations = [
            (
                k,
                "no cache"
                if k == "uncached"
                else f"{k[len('cache_ttl_') :]} response cache (default), each client its own nurse session",
            )
            for k in api
            if k == "uncached" or k.startswith("cache_ttl")
        ]
        for key, how in configurations:
            for name, label in (("patient_list", "patient list"), ("speed_24h", "24-hour speed history")):
                if name in api[key]:
                    r = api[key][name]
                    rows.append(
                        (
                            f"API {label}, {api['clients']} clients, {api['patients']} patients × {api['days']} days, {how}",
                            f"p50 {r['p50_ms']} ms, p99 {r['p99_ms']} ms, {r['requests_per_s']:,.0f} req/s, {r['errors']} errors",
                            "p99 ≤ 50 ms",
                        )
                    )
    lines = [f"Measured {figures['date']} on {figures['machine']}.", "", "| figure | value | target |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)
