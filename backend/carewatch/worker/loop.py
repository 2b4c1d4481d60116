"""``Worker``: one process's loop over planning, fast falls, windows, offline
checks, heartbeats and (in a thread) webhook delivery.

Any number of workers may run against one database: windows and fast-fall
cursors are claimed row by row with ``FOR UPDATE SKIP LOCKED`` and a lease;
alert creation serialises per patient.  A worker that dies leaves a lease
that expires after ``lease_s``; the next worker analyses the window again
and its results replace the earlier ones.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from datetime import datetime, timedelta
from zoneinfo import ZoneInfo

from carewatch.alerts.delivery import Dispatcher
from carewatch.alerts.service import raise_and_notify
from carewatch.alerts.settings import WebhookSettings
from carewatch.behaviour import rules
from carewatch.behaviour.falls import FallDetector
from carewatch.signal.pipeline import Pipeline
from carewatch.store import alerts as alert_store
from carewatch.store import analysis as store
from carewatch.store import queries
from carewatch.store.analysis_models import AnalysisWindow
from carewatch.store.db import Database
from carewatch.store.models import Device, Patient, utcnow
from carewatch.worker import fastfall
from carewatch.worker.analyse import analyse_window, calibration_from_document
from carewatch.worker.settings import WorkerSettings

log = logging.getLogger(__name__)


def _calibration(session, device: Device, at: datetime):
    cal = queries.calibration_at(session, device.id, at)
    return calibration_from_document(cal.document if cal else None, device.n_sensors, device.sampling_hz,
                                     device.separation_m, cal.version if cal else None)


class Worker:
    """The analysis worker of one process.

    Parameters
    ----------
    db : Database
    pepper : bytes
        Server secret (decrypts webhook secrets).
    settings, webhook_settings : optional
        Defaults from the environment.
    worker_id : str, optional
        Unique name; host, pid and a random suffix by default.
    """

    def __init__(self, db: Database, pepper: bytes, settings: WorkerSettings | None = None,
                 webhook_settings: WebhookSettings | None = None, worker_id: str | None = None) -> None:
        self.db = db
        self.pepper = pepper
        self.settings = settings or WorkerSettings()
        self.webhooks = webhook_settings or WebhookSettings()
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.pipeline = Pipeline()
        self.detector = FallDetector()
        self.started_at = utcnow()
        self.counters = {"windows": 0, "falls": 0, "deliveries": 0}

    # -- windows ---------------------------------------------------------------------------
    def plan(self) -> int:
        s = self.settings
        with self.db.write() as session:
            return store.plan_windows(session, window_s=s.window_s, context_s=s.context_s, grace_s=s.ready_grace_s,
                                      reopen_delay_s=s.reopen_delay_s, now=utcnow())

    def run_one(self) -> bool:
        """Claim, analyse and store one window; False when none is ready."""
        with self.db.write() as session:
            w = store.claim_window(session, self.worker_id, self.settings.lease_s, utcnow())
            if w is None:
                return False
            wid, token, device_id, patient_id, start_at, end_at = (
                w.id, w.lease_token, w.device_id, w.patient_id, w.start_at, w.end_at)
        try:
            self._analyse(wid, token, device_id, patient_id, start_at, end_at)
        except Exception as exc:  # a bad window must not stop the worker
            log.exception("window %s failed", wid)
            self._failed(wid, token, exc)
        return True

    def _analyse(self, wid, token, device_id, patient_id, start_at, end_at) -> None:
        ctx = timedelta(seconds=self.settings.context_s)
        if patient_id is None:
            with self.db.write() as session:
                w = store.holding_lease(session, wid, token)
                if w is not None:
                    _, ids = store.load_window_frames(session, device_id, start_at, end_at)
                    store.finish_window(session, w, ids, utcnow(), status="skipped")
            return
        with self.db.session() as session:
            device = session.get(Device, device_id)
            patient = session.get(Patient, patient_id)
            calibration = _calibration(session, device, start_at)
            th = rules.Thresholds.with_overrides(store.thresholds_of(session, patient_id))
            frames, chunk_ids = store.load_window_frames(session, device_id, start_at - ctx, end_at + ctx)
            n_sensors, fs, sep, tz = device.n_sensors, device.sampling_hz, device.separation_m, patient.timezone
        analysis = analyse_window(frames, start_at=start_at, end_at=end_at, n_sensors=n_sensors, sampling_hz=fs,
                                  separation_m=sep, calibration=calibration, pipeline=self.pipeline, tz=tz,
                                  thresholds=th, min_segment_s=self.settings.min_segment_s, worker=self.worker_id)
        if self.settings.analysis_delay_s:
            time.sleep(self.settings.analysis_delay_s)
        with self.db.write() as session:
            w = store.holding_lease(session, wid, token)
            if w is None:
                log.warning("lease of window %s lost; results dropped", wid)
                return
            store.lock_patient(session, patient_id)
            store.replace_results(session, w, analysis.result, analysis.bouts, analysis.events)
            store.finish_window(session, w, chunk_ids, utcnow())
            session.flush()
            store.refresh_daily(session, patient_id, analysis.result["local_day"])
            self._apply_rules(session, w, analysis, tz, th)
        self.counters["windows"] += 1

    def _failed(self, wid: int, token: str, exc: Exception) -> None:
        with self.db.write() as session:
            w = store.holding_lease(session, wid, token)
            if w is None:
                return
            w.error = f"{type(exc).__name__}: {exc}"[:500]
            w.lease_owner = w.lease_token = w.lease_expires_at = None
            if w.attempts >= self.settings.max_attempts:
                w.status = "failed"
            else:
                w.status, w.ready_at = "pending", utcnow() + timedelta(seconds=self.settings.retry_delay_s)

    def _apply_rules(self, session, w: AnalysisWindow, analysis, tz: str, th: rules.Thresholds) -> None:
        pid = w.patient_id
        candidates = rules.falls([{"at": e["at"], **e["details"], "path": "window"} for e in analysis.events])
        bouts = store.recent_bouts(session, pid, w.start_at - timedelta(hours=2))
        candidates += [c for c in rules.wandering(bouts, th) if c.end_at > w.start_at]
        since = w.start_at - timedelta(seconds=th.inactivity_max_s + self.settings.window_s)
        minutes = store.recent_minutes(session, pid, since)
        candidates += [c for c in rules.inactivity(minutes, tz, th) if c.end_at > w.start_at]
        candidates += [c for c in rules.night_activity(minutes, tz, th) if c.end_at > w.start_at]
        drift = rules.calibration_drift(analysis.result["still_gravity"], w.start_at, w.end_at, th)
        candidates += [drift] if drift else []
        unusual = self._unusual_hour(session, w, tz, th)
        candidates += [unusual] if unusual else []
        for c in candidates:
            _, created = raise_and_notify(session, pid, c, self.webhooks, window_id=w.id, actor=self.worker_id)
            if created and c.kind == "fall":
                self.counters["falls"] += 1

    def _unusual_hour(self, session, w: AnalysisWindow, tz: str, th: rules.Thresholds):
        """When the window closes a local hour: that hour against the same hour of earlier days."""
        zone = ZoneInfo(tz)
        end_local = w.end_at.astimezone(zone)
        if end_local.minute or end_local.second:
            return None
        hour_start = w.end_at - timedelta(hours=1)
        rows = store.window_activity(session, w.patient_id, hour_start - timedelta(days=th.baseline_days, hours=1),
                                     w.end_at)
        hours: dict[datetime, list[float]] = {}
        for start_at, active_s, covered_s in rows:
            key = start_at.astimezone(zone).replace(minute=0, second=0, microsecond=0, tzinfo=None)
            acc = hours.setdefault(key, [0.0, 0.0])
            acc[0] += active_s
            acc[1] += covered_s
        key = hour_start.astimezone(zone).replace(minute=0, second=0, microsecond=0, tzinfo=None)
        if key not in hours or hours[key][1] < 1800:
            return None
        baseline = [hours[k][0] for d in range(1, th.baseline_days + 1)
                    if (k := key - timedelta(days=d)) in hours and hours[k][1] >= 1800]
        return rules.unusual_activity(hour_start, hours[key][0], baseline, th)

    # -- fast falls ------------------------------------------------------------------------
    def scan_falls(self) -> int:
        """Judge newly arrived impacts of every board; returns the number of new fall alerts."""
        after = fastfall.required_after_s(self.detector)
        with self.db.write() as session:
            store.ensure_fall_scans(session, self.settings.fall_lookback_s)
        with self.db.session() as session:
            due = store.fall_scan_due(session, after)
        found = 0
        for device_id in due:
            with self.db.write() as session:
                cursor = store.lock_fall_scan(session, device_id)
                if cursor is None:
                    continue
                device = session.get(Device, device_id)
                oldest = device.last_frame_at - timedelta(seconds=self.settings.fall_lookback_s)
                if cursor.scanned_until < oldest:  # long outage: windows will judge the rest
                    cursor.scanned_until = oldest
                lo, hi = fastfall.scan_range(cursor.scanned_until, device.last_frame_at, self.detector)
                frames, _ = store.load_window_frames(session, device_id, lo, hi)
                result = fastfall.scan(frames, cursor=cursor.scanned_until, n_sensors=device.n_sensors,
                                       sampling_hz=device.sampling_hz,
                                       calibration=_calibration(session, device, cursor.scanned_until),
                                       detector=self.detector)
                for fall in result.falls:
                    pid = queries.patient_for_device_at(session, device_id, fall["at"])
                    if pid is None:
                        continue
                    event = {k: v for k, v in fall.items() if k not in ("t", "type")}
                    _, created = raise_and_notify(session, pid, rules.falls([event])[0], self.webhooks,
                                                  actor=self.worker_id)
                    found += created
                cursor.scanned_until = max(cursor.scanned_until, result.scanned_until)
                cursor.updated_at = utcnow()
        self.counters["falls"] += found
        return found

    # -- offline boards, heartbeat ---------------------------------------------------------
    def check_offline(self) -> int:
        """Raise ``sensor_offline`` for silent boards, resolve it when frames resume."""
        now = utcnow()
        raised = 0
        with self.db.write() as session:
            for pid, device_id, serial, last, since in store.open_assignments(session):
                th = rules.Thresholds.with_overrides(store.thresholds_of(session, pid))
                c = rules.sensor_offline(device_id, serial, last, since, now, th)
                if c is not None:
                    raised += raise_and_notify(session, pid, c, self.webhooks, actor=self.worker_id)[1]
                    continue
                for alert in alert_store.list_alerts(session, pid, kind="sensor_offline"):
                    if alert.status != "resolved" and alert.evidence.get("device_id") == device_id:
                        alert_store.resolve(session, alert.id, self.worker_id, "frames resumed")
        return raised

    def beat(self) -> None:
        with self.db.write() as session:
            store.heartbeat(session, self.worker_id, hostname=socket.gethostname(), pid=os.getpid(),
                            started_at=self.started_at, counters=self.counters, now=utcnow())

    # -- the loop --------------------------------------------------------------------------
    def _deliver_loop(self, stop: threading.Event) -> None:
        dispatcher = Dispatcher(self.db, self.pepper, self.webhooks, self.worker_id)
        try:
            while not stop.is_set():
                try:
                    n = dispatcher.run_once()
                except Exception:
                    log.exception("webhook dispatch failed")
                    n = 0
                self.counters["deliveries"] += n
                if not n:
                    stop.wait(self.webhooks.poll_s)
        finally:
            dispatcher.close()

    def run(self, stop: threading.Event, *, until_idle: bool = False) -> None:
        """Loop until ``stop`` is set (or, with ``until_idle``, until no window is ready)."""
        s = self.settings
        delivery = None
        if s.deliveries and not until_idle:
            delivery = threading.Thread(target=self._deliver_loop, args=(stop,), name="webhooks", daemon=True)
            delivery.start()
        due = {"plan": 0.0, "falls": 0.0, "offline": 0.0, "beat": 0.0}
        periods = {"plan": s.plan_s, "falls": s.fall_scan_s, "offline": s.offline_check_s, "beat": s.heartbeat_s}
        actions = {"plan": self.plan, "falls": self.scan_falls, "offline": self.check_offline, "beat": self.beat}
        try:
            while not stop.is_set():
                now = time.monotonic()
                for name, action in actions.items():
                    if now >= due[name] and not (until_idle and name == "offline"):
                        try:
                            action()
                        except Exception:
                            log.exception("%s failed", name)
                        due[name] = now + periods[name]
                if not self.run_one():
                    if until_idle:
                        self.plan()
                        if not self.run_one():
                            return
                        continue
                    stop.wait(s.poll_s)
        finally:
            if delivery is not None:
                stop.set()
                delivery.join(self.webhooks.timeout_s + 5)
