"""Helpers for the worker, rules, alerts and webhook tests (no tests here)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np

from carewatch.alerts import repository as alerts_repo
from carewatch.calibration import repository as calibration_repo
from carewatch.devices import repository as devices_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.patients import repository as patients_repo
from carewatch.webhooks.settings import WebhookSettings
from carewatch.worker.settings import WorkerSettings

T0 = datetime(2026, 12, 1, 10, 0, tzinfo=UTC)
PEPPER = b"test-pepper"


def fast_settings(**overrides) -> WorkerSettings:
    """One-minute windows, short context and no waiting: tests finish in seconds."""
    values = {
        "window_s": 60.0,
        "context_s": 15.0,
        "ready_grace_s": 0.0,
        "reopen_delay_s": 0.0,
        "lease_s": 30.0,
        "poll_s": 0.05,
        "plan_s": 0.1,
        "fall_scan_s": 0.1,
        "offline_check_s": 3600.0,
        "heartbeat_s": 1.0,
        "fall_lookback_s": 3600.0,
    }
    values.update(overrides)
    return WorkerSettings(**values)


def hook_settings(**overrides) -> WebhookSettings:
    values = {
        "allow_private_targets": True,
        "poll_s": 0.05,
        "retry_schedule_s": (0.0, 0.3, 0.3, 0.3),
        "jitter_fraction": 0.1,
    }
    values.update(overrides)
    return WebhookSettings(**values)


def add_board(
    db,
    sim,
    *,
    serial: str,
    radio_id: int,
    start_at: datetime = T0,
    tz: str = "UTC",
    thresholds: dict | None = None,
    patient_id: int | None = None,
    calibration=None,
) -> tuple[int, int]:
    """A patient (a new one, or ``patient_id``) wearing a new board from an hour before ``start_at``, with the
    simulation's calibration (or ``calibration``: one the board no longer matches, for a drift)."""
    rec = sim.recording
    with db.write() as s:
        patient = (
            patients_repo.create_patient(s, f"Patient {serial}", timezone=tz)
            if patient_id is None
            else patients_repo.get_patient(s, patient_id)
        )
        device = devices_repo.register_device(
            s,
            serial_number=serial,
            radio_id=radio_id,
            kind=sim.board,
            separation_m=rec.separation_m,
            sampling_hz=rec.sampling_hz,
        )
        devices_repo.assign_device(s, device.id, patient.id, start_at - timedelta(hours=1))
        calibration_repo.add_calibration(
            s, device.id, (calibration or sim.calibration).to_json(), effective_from=start_at - timedelta(hours=1)
        )
        if thresholds:
            alerts_repo.set_thresholds(s, patient.id, thresholds)
        return patient.id, device.id


def ingest_sim(
    db,
    device_id: int,
    sim,
    *,
    start_at: datetime = T0,
    start_seq: int = 0,
    lo_s: float = 0.0,
    hi_s: float | None = None,
    pieces: int = 1,
) -> int:
    """Store frames ``[lo_s, hi_s)`` of the simulation through ``ingest_repo.ingest_runs``; returns frames stored."""
    rec = sim.recording
    fs = rec.sampling_hz
    counts = sim.board_counts()
    lo, hi = int(round(lo_s * fs)), len(counts) if hi_s is None else int(round(hi_s * fs))
    stored = 0
    for a, b in zip(np.linspace(lo, hi, pieces + 1)[:-1].astype(int), np.linspace(lo, hi, pieces + 1)[1:].astype(int)):
        a, b = int(a), int(b)
        run = ingest_repo.FrameRun(start_seq + a, start_at + timedelta(seconds=a / fs), counts[a:b])
        with db.write() as s:
            stored += ingest_repo.ingest_runs(s, {device_id: [run]})[device_id][0].stored
    return stored


def worker_env(url: str, **settings) -> dict:
    """Environment of a ``carewatch worker`` subprocess: database, pepper, fast settings."""
    import os

    env = dict(os.environ)
    env.update(
        {
            "DATABASE_URL": url,
            "CAREWATCH_SECRET_KEY": PEPPER.decode(),
            "CAREWATCH_MIGRATE_ON_START": "false",
            "CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS": "true",
            "CAREWATCH_WEBHOOK_POLL_S": "0.05",
        }
    )
    for name, value in fast_settings().model_dump().items():
        env[f"CAREWATCH_WORKER_{name.upper()}"] = str(value).lower() if isinstance(value, bool) else str(value)
    for name, value in settings.items():
        env[name] = str(value)
    return env


def start_worker(url: str, log_path, worker_id: str, **settings):
    """A real ``carewatch worker`` process (stdout and stderr to ``log_path``)."""
    import subprocess
    import sys

    log = open(log_path, "ab")
    return subprocess.Popen(
        [sys.executable, "-m", "carewatch", "worker", "--worker-id", worker_id],
        env=worker_env(url, **settings),
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def wait_for(predicate, timeout_s: float, interval_s: float = 0.05):
    """Poll ``predicate`` until it returns something truthy; fail after ``timeout_s``."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"condition not met within {timeout_s} s")


def stop_process(proc, timeout_s: float = 60.0) -> None:
    """SIGTERM, then SIGKILL after ``timeout_s``: generous, because a worker finishes its window first and on a
    loaded machine (the whole suite on two cores) that can take many seconds; the clean exit is what is tested."""
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except Exception:
            proc.kill()
            proc.wait()
