"""Prometheus metrics: request latency (middleware), database gauges read at scrape time, and the PDF
reports the answering process prints and keeps waiting.

With several uvicorn worker processes (``carewatch serve --workers N`` sets
``PROMETHEUS_MULTIPROC_DIR``), every process writes its latency histogram to
that directory and a scrape, whichever process answers it, reports the sum
over all of them (prometheus_client's multiprocess mode).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from datetime import timedelta

from fastapi import FastAPI
from prometheus_client import CollectorRegistry, Histogram, multiprocess
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from carewatch.reports.pool import RenderPool
from carewatch.results import repository as results_repo
from carewatch.store.db import Database
from carewatch.store.models import utcnow
from carewatch.webhooks.enums import DeliveryStatus
from carewatch.windows.enums import WindowStatus

RATE_WINDOW_S = 60.0
BUCKETS = (0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0)


class DatabaseCollector:
    """Ingest rate, window backlog, alerts and webhook failures, from the database at each scrape."""

    def __init__(self, db_of: Callable[[], Database | None]) -> None:
        self._db_of = db_of  # the app's Database (created at startup)

    def collect(self) -> Iterator[Metric]:
        db = self._db_of()
        if db is None:
            return
        now = utcnow()
        with db.session() as s:
            c = results_repo.metric_counts(s, now - timedelta(seconds=RATE_WINDOW_S))
        rate = GaugeMetricFamily(
            "carewatch_ingest_frames_per_second", f"Frames stored per second over the last {RATE_WINDOW_S:g} s"
        )
        rate.add_metric([], c.frames_recent / RATE_WINDOW_S)
        yield rate
        windows = GaugeMetricFamily("carewatch_windows", "Analysis windows by status", labels=["status"])
        for status, n in sorted(c.windows.items()):
            windows.add_metric([status], n)
        yield windows
        backlog = GaugeMetricFamily("carewatch_window_backlog", "Windows pending or running")
        backlog.add_metric([], c.windows.get(WindowStatus.PENDING, 0) + c.windows.get(WindowStatus.RUNNING, 0))
        yield backlog
        alerts = GaugeMetricFamily(
            "carewatch_alerts", "Alerts by kind, severity and status", labels=["kind", "severity", "status"]
        )
        for a in c.alerts:
            alerts.add_metric([a.kind, a.severity, a.status], a.count)
        yield alerts
        deliveries = GaugeMetricFamily(
            "carewatch_webhook_deliveries", "Webhook deliveries by status", labels=["status"]
        )
        for status, n in sorted(c.deliveries.items()):
            deliveries.add_metric([status], n)
        yield deliveries
        failures = CounterMetricFamily("carewatch_webhook_failures", "Webhook deliveries that failed for good")
        failures.add_metric([], c.deliveries.get(DeliveryStatus.FAILED, 0))
        yield failures
        disabled = GaugeMetricFamily("carewatch_webhook_subscriptions_disabled", "Disabled webhook endpoints")
        disabled.add_metric([], c.subscriptions_disabled)
        yield disabled


class RenderCollector:
    """The PDF reports this process prints and keeps waiting now, and the most it printed at once."""

    def __init__(self, pool_of: Callable[[], RenderPool | None]) -> None:
        self._pool_of = pool_of  # the app's RenderPool (created at startup)

    def collect(self) -> Iterator[Metric]:
        pool = self._pool_of()
        if pool is None:
            return
        state = pool.state()
        renders = GaugeMetricFamily(
            "carewatch_report_renders", "PDF reports of the answering API process by state", labels=["state"]
        )
        renders.add_metric(["running"], state.running)
        renders.add_metric(["waiting"], state.waiting)
        yield renders
        peak = GaugeMetricFamily(
            "carewatch_report_renders_peak", "Most PDF reports the answering API process printed at once"
        )
        peak.add_metric([], state.peak_running)
        yield peak


def make_registry(app: FastAPI) -> tuple[CollectorRegistry, Histogram]:
    registry = CollectorRegistry()
    shared = bool(os.environ.get("PROMETHEUS_MULTIPROC_DIR"))
    latency = Histogram(
        "carewatch_http_request_duration_seconds",
        "HTTP request latency",
        ["method", "route", "status"],
        registry=None if shared else registry,
        buckets=BUCKETS,
    )
    if shared:
        multiprocess.MultiProcessCollector(registry)
    registry.register(DatabaseCollector(lambda: getattr(app.state, "db", None)))
    registry.register(RenderCollector(lambda: getattr(app.state, "render_pool", None)))
    return registry, latency


def _template(scope: Scope) -> str:
    """The matched route as a template (``/api/v1/patients/{patient_id}``), or ``unmatched``."""
    if scope.get("route") is None:
        return "unmatched"
    path = scope["path"]
    for name, value in scope.get("path_params", {}).items():
        path = path.replace(f"/{value}", f"/{{{name}}}", 1)
    return path


class LatencyMiddleware:
    """Pure ASGI middleware timing every HTTP request by route template."""

    def __init__(self, app: ASGIApp, histogram_of: Callable[[], Histogram]) -> None:
        self.app = app
        self._histogram_of = histogram_of

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        start = time.perf_counter()
        status = {"code": 500}

        async def _send(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, _send)
        finally:
            path = _template(scope)
            self._histogram_of().labels(scope["method"], path, str(status["code"])).observe(time.perf_counter() - start)
