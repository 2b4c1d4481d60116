"""Worker benchmark on PostgreSQL: seconds per 10-minute window (read + analyse +
write), windows per second with N worker processes, and fall-to-webhook latency.

A scratch database is created (and dropped) on the server of
``database_url``.  Each patient wears a two-sensor board recording the
``mixed`` scenario for ``windows`` × 10 minutes; frames go in through the
store's idempotent ingest.  The per-window cost is measured again for residents
wearing the IMU slipper board on the foot, walking a set fraction of every
window (:mod:`carewatch.bench.slipper`; each level on its own scratch database,
after one warm-up window that loads the compiled filters).  Per-window time is measured in process over all
windows; windows/s with real ``carewatch worker`` processes started first
and released together (their start-up is not counted); the fall latency
streams a simulated fall in real time and takes the time from the commit of
the batch that completes the detector's evidence to the verified webhook
arriving at a real HTTP receiver.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from carewatch.bench.slipper import SlipperResident, slipper_resident
from carewatch.calibration import repository as calibration_repo
from carewatch.devices import repository as devices_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.patients import repository as patients_repo
from carewatch.signal.boards import BoardKind
from carewatch.signal.falls import FallDetector
from carewatch.signal.types import Calibration
from carewatch.sim import simulate
from carewatch.store import migrate
from carewatch.store.db import Database, create_postgres_database, drop_postgres_database
from carewatch.store.models import utcnow
from carewatch.webhooks.listen import Receiver
from carewatch.webhooks.service import subscribe
from carewatch.webhooks.settings import WebhookSettings
from carewatch.windows import repository as windows_repo
from carewatch.windows.planner import floor_time
from carewatch.worker import repository as worker_repo
from carewatch.worker.fastfall import required_after_s
from carewatch.worker.loop import Worker
from carewatch.worker.settings import WorkerSettings

ADMIN_URL = "postgresql://postgres@127.0.0.1:5432/postgres"
PEPPER = "bench-worker-pepper"
WINDOW_S = 600.0
TARGET_WINDOW_S = 0.050
TARGET_FALL_S = 5.0
SLIPPER_WALKING = (0.05, 0.30)
"""Fractions of each 10-minute window the slipper residents walk."""
FAR = datetime(2999, 1, 1, tzinfo=UTC)


def _worker_settings() -> dict:
    return {
        "window_s": WINDOW_S,
        "context_s": 30.0,
        "ready_grace_s": 0.0,
        "reopen_delay_s": 0.0,
        "poll_s": 0.05,
        "plan_s": 1.0,
        "fall_scan_s": 0.2,
        "heartbeat_s": 0.5,
    }


def _env(url: str) -> dict:
    env = dict(os.environ)
    env.update(
        {
            "DATABASE_URL": url,
            "CAREWATCH_SECRET_KEY": PEPPER,
            "CAREWATCH_MIGRATE_ON_START": "false",
            "CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS": "true",
            "CAREWATCH_WEBHOOK_POLL_S": "0.05",
        }
    )
    env.update({f"CAREWATCH_WORKER_{k.upper()}": str(v) for k, v in _worker_settings().items()})
    return env


def _add_board(db: Database, sim, i: int, start_at: datetime) -> tuple[int, int]:
    rec = sim.recording
    return _register(db, i, start_at, sim.board, rec.separation_m, rec.sampling_hz, sim.calibration)


def _register(
    db: Database,
    i: int,
    start_at: datetime,
    kind: BoardKind,
    separation_m: float | None,
    sampling_hz: float,
    calibration: Calibration,
) -> tuple[int, int]:
    """A patient wearing a new board of ``kind`` with ``calibration`` since a day before ``start_at``."""
    with db.write() as s:
        patient = patients_repo.create_patient(s, f"Bench patient {i}")
        device = devices_repo.register_device(
            s,
            serial_number=f"BENCH-{i}",
            radio_id=0xBE0000 + i,
            kind=kind,
            separation_m=separation_m,
            sampling_hz=sampling_hz,
        )
        devices_repo.assign_device(s, device.id, patient.id, start_at - timedelta(days=1))
        calibration_repo.add_calibration(
            s, device.id, calibration.to_json(), effective_from=start_at - timedelta(days=1)
        )
        return patient.id, device.id


def _ingest(db: Database, device_id: int, counts: np.ndarray, start_at: datetime, lo: int, hi: int, fs: float) -> None:
    run = ingest_repo.FrameRun(lo, start_at + timedelta(seconds=lo / fs), counts[lo:hi])
    with db.write() as s:
        ingest_repo.ingest_runs(s, {device_id: [run]})


def _ingest_all(db: Database, device: int, counts: np.ndarray, start: datetime, fs: float) -> None:
    step = int(60 * fs)
    for lo in range(0, len(counts), step):
        _ingest(db, device, counts, start, lo, min(lo + step, len(counts)), fs)


def _start(windows: int) -> datetime:
    """The first window's start: ``windows`` × 10 minutes then end well in the past."""
    return floor_time(utcnow(), WINDOW_S) - timedelta(seconds=WINDOW_S * (windows + 2))


def _load(db: Database, patients: int, windows: int) -> tuple[int, list[float]]:
    """Patients with ``windows`` × 10 minutes of frames, ending well in the past; returns the window count and
    each window's walking fraction (the simulation's truth: not still)."""
    start = _start(windows)
    walking = []
    for i in range(patients):
        sim = simulate("mixed", seed=100 + i, duration_s=windows * WINDOW_S)
        _, device = _add_board(db, sim, i, start)
        per = int(round(WINDOW_S * sim.recording.sampling_hz))
        walking += [float((~sim.truth.still[w * per : (w + 1) * per]).mean()) for w in range(windows)]
        _ingest_all(db, device, sim.board_counts(), start, sim.recording.sampling_hz)
    return patients * windows, walking


def _load_slipper(db: Database, residents: list[SlipperResident], first: int) -> None:
    start = _start(len(residents[0].walking))
    for i, r in enumerate(residents, start=first):
        _, device = _register(db, i, start, r.board, None, r.sampling_hz, r.calibration)
        _ingest_all(db, device, r.counts, start, r.sampling_hz)


def _run_windows(db: Database) -> list[dict]:
    """Every ready window analysed by one in-process worker; its timings per window."""
    settings = WebhookSettings(allow_private_targets=True)
    worker = Worker(db, PEPPER.encode(), WorkerSettings(**_worker_settings()), settings, worker_id="bench-inproc")
    worker.plan()
    while worker.run_one():
        pass
    return list(worker.timings)


def _per_window(db: Database) -> dict:
    rows = _run_windows(db)
    total = sorted(r["read_s"] + r["analyse_s"] + r["write_s"] for r in rows)
    return {
        "windows": len(rows),
        "frames_per_window": int(statistics.median(r["frames"] for r in rows)),
        "median_s": statistics.median(total),
        "p95_s": total[int(0.95 * (len(total) - 1))],
        "read_s": statistics.median(r["read_s"] for r in rows),
        "analyse_s": statistics.median(r["analyse_s"] for r in rows),
        "write_s": statistics.median(r["write_s"] for r in rows),
        "pipeline_s": statistics.median(r["pipeline_s"] for r in rows),
        "pipeline_share": statistics.median(
            r["pipeline_s"] / max(r["read_s"] + r["analyse_s"] + r["write_s"], 1e-9) for r in rows
        ),
        # CPU time of the worker process (not the database server's): steadier than wall-clock on a busy machine.
        "cpu_median_s": statistics.median(r["read_cpu_s"] + r["analyse_cpu_s"] + r["write_cpu_s"] for r in rows),
        "read_cpu_s": statistics.median(r["read_cpu_s"] for r in rows),
        "analyse_cpu_s": statistics.median(r["analyse_cpu_s"] for r in rows),
        "write_cpu_s": statistics.median(r["write_cpu_s"] for r in rows),
        "load_average": os.getloadavg()[0],
    }


def _walking(fractions: list[float]) -> dict:
    return {"mean": statistics.fmean(fractions), "min": min(fractions), "max": max(fractions)}


def _slipper_level(admin: str, walking: float, patients: int, windows: int) -> dict:
    """Per-window cost of ``patients`` slipper residents walking ``walking`` of every window, on a fresh database."""
    seed = 20_000 + round(walking * 1000)
    warm_up = slipper_resident(walking=walking, windows=1, seed=seed)
    residents = [slipper_resident(walking=walking, windows=windows, seed=seed + 1 + i) for i in range(patients)]
    with _scratch(admin, "slipper") as (_, db):
        _load_slipper(db, [warm_up], 0)
        _run_windows(db)  # the first foot window of a process loads the compiled filters
        _load_slipper(db, residents, 1)
        per = _per_window(db)
    return {
        "walking_target": walking,
        "walking": _walking([f for r in residents for f in r.walking]),
        "patients": patients,
        **per,
    }


@contextmanager
def _scratch(admin: str, tag: str = "") -> Iterator[tuple[str, Database]]:
    """A migrated scratch database on the server of ``admin``, dropped afterwards."""
    name = f"carewatch_bench_worker_{tag}{uuid.uuid4().hex[:8]}"
    url = create_postgres_database(admin, name)
    db = None
    try:
        migrate.upgrade(url)
        db = Database(url)
        yield url, db
    finally:
        if db is not None:
            db.dispose()
        drop_postgres_database(admin, name)


def _start_workers(url: str, n: int, workdir: Path, tag: str) -> list[subprocess.Popen]:
    return [
        subprocess.Popen(
            [sys.executable, "-m", "carewatch", "worker", "--worker-id", f"{tag}-{i}"],
            env=_env(url),
            stdout=open(workdir / f"{tag}-{i}.log", "ab"),
            stderr=subprocess.STDOUT,
        )
        for i in range(n)
    ]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _wait(predicate, timeout_s: float, interval_s: float = 0.02):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise RuntimeError(f"benchmark condition not met within {timeout_s} s")


def _throughput(db: Database, url: str, n: int, workdir: Path) -> dict:
    """Windows/s of ``n`` worker processes over every window (all re-opened at once)."""
    with db.write() as s:
        total = windows_repo.hold_all_windows(s, FAR)
    tag = f"w{n}x{uuid.uuid4().hex[:4]}"
    procs = _start_workers(url, n, workdir, tag)
    try:

        def ready():
            with db.session() as s:
                return worker_repo.heartbeats_like(s, f"{tag}-") == n

        _wait(ready, 120, 0.1)
        with db.write() as s:
            windows_repo.release_all_windows(s, utcnow())
        t0 = time.perf_counter()

        def done():
            with db.session() as s:
                return windows_repo.windows_not_done(s) == 0

        _wait(done, 600, 0.01)
        seconds = time.perf_counter() - t0
    finally:
        _stop(procs)
    return {"workers": n, "windows": total, "seconds": seconds, "windows_per_s": total / seconds}


def _fall_latency(db: Database, url: str, falls: int, workdir: Path) -> dict:
    """Median and worst time from the evidence-completing commit to the verified webhook."""
    receiver = Receiver(None).start()
    settings = WebhookSettings(allow_private_targets=True)
    procs = _start_workers(url, 1, workdir, "fall")
    detector = FallDetector()
    latencies = []
    try:
        _wait(lambda: _heartbeats(db, "fall-0"), 120, 0.1)
        for k in range(falls):
            sim = simulate("fall", seed=k + 1, duration_s=20.0)
            fs = sim.recording.sampling_hz
            counts = sim.recording.samples.reshape(len(sim.recording.samples), -1)
            impact = sim.truth.falls[0]
            prefix = impact - 3.0
            board_t0 = utcnow() - timedelta(seconds=prefix)
            patient, device = _add_board(db, sim, 1000 + k, board_t0)
            with db.write() as s:
                _, receiver.secret = subscribe(s, PEPPER.encode(), settings, patient, receiver.url, kinds=["fall"])
            n_before = len(receiver.verified())
            commits = []
            done = int(prefix * fs)
            _ingest(db, device, counts, board_t0, 0, done, fs)
            wall0 = time.perf_counter() - prefix
            while len(receiver.verified()) == n_before and done < len(counts):
                time.sleep(0.2)
                upto = min(len(counts), int((time.perf_counter() - wall0) * fs))
                if upto > done:
                    _ingest(db, device, counts, board_t0, done, upto, fs)
                    commits.append((upto / fs, time.time()))
                    done = upto
            got = _wait(lambda n_before=n_before: receiver.verified()[n_before:], 30)[0]
            detected = datetime.fromisoformat(got["payload"]["data"]["start_at"])
            need = (detected - board_t0).total_seconds() + required_after_s(detector)
            committed = next(at for board_s, at in commits if board_s >= need)
            latencies.append(got["at"] - committed)
    finally:
        _stop(procs)
        receiver.stop()
    return {"falls": falls, "median_s": statistics.median(latencies), "max_s": max(latencies), "all_s": latencies}


def _heartbeats(db: Database, worker_id: str) -> bool:
    with db.session() as s:
        return worker_repo.heartbeats_like(s, worker_id) > 0


def run_worker_bench(
    *,
    database_url: str | None = None,
    patients: int = 8,
    windows: int = 6,
    workers: tuple[int, ...] = (1, 4),
    falls: int = 3,
    workdir: str | None = None,
    slipper: bool = True,
    slipper_walking: tuple[float, ...] = SLIPPER_WALKING,
) -> dict:
    """Run the measurements on scratch PostgreSQL databases; returns the figures.

    ``slipper``: also the per-window cost of residents wearing the IMU slipper
    board, one row per fraction of ``slipper_walking`` (each ``patients`` ×
    ``windows``), after the clothing board's figures.
    """
    admin = database_url or ADMIN_URL
    with _scratch(admin) as (url, db), tempfile.TemporaryDirectory(dir=workdir) as tmp:
        t0 = time.perf_counter()
        n_windows, walking = _load(db, patients, windows)
        load_s = time.perf_counter() - t0
        per_window = {**_per_window(db), "walking": _walking(walking)}
        throughput = [_throughput(db, url, n, Path(tmp)) for n in workers]
        fall = _fall_latency(db, url, falls, Path(tmp)) if falls else None
    levels = [_slipper_level(admin, w, patients, windows) for w in slipper_walking] if slipper else []
    return {
        "patients": patients,
        "windows": n_windows,
        "cpus": os.cpu_count(),
        "load_s": load_s,
        "per_window": per_window,
        "throughput": throughput,
        "fall_to_webhook": fall,
        "slipper": levels,
        "targets": {"per_window_s": TARGET_WINDOW_S, "fall_to_webhook_s": TARGET_FALL_S},
    }


def format_worker_bench(r: dict) -> str:
    """A markdown table of the figures."""
    w = r["per_window"]
    lines = [
        f"worker benchmark (PostgreSQL): {r['patients']} patients x {r['windows'] // max(r['patients'], 1)} "
        f"10-minute windows, {r['cpus']} CPUs",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| seconds per 10-minute window (read + analyse + write), median | {w['median_s'] * 1000:.1f} ms "
        f"| ≤ {TARGET_WINDOW_S * 1000:.0f} ms |",
        f"| … p95 | {w['p95_s'] * 1000:.1f} ms | |",
        f"| … read / analyse / write (medians) | {w['read_s'] * 1000:.1f} / {w['analyse_s'] * 1000:.1f} / "
        f"{w['write_s'] * 1000:.1f} ms | |",
        f"| … of which the signal pipeline (`Pipeline.run`) | {w['pipeline_s'] * 1000:.1f} ms | |",
        f"| worker CPU time per window, median (read / analyse / write) | {w['cpu_median_s'] * 1000:.1f} ms "
        f"({w['read_cpu_s'] * 1000:.1f} / {w['analyse_cpu_s'] * 1000:.1f} / {w['write_cpu_s'] * 1000:.1f}) | |",
        f"| machine load average during the run (1 min) | {w['load_average']:.1f} | |",
    ]
    for t in r["throughput"]:
        lines.append(
            f"| windows/s with {t['workers']} worker process{'es' if t['workers'] > 1 else ''} "
            f"| {t['windows_per_s']:.1f} ({t['windows']} windows in {t['seconds']:.2f} s) | |"
        )
    if r.get("fall_to_webhook"):
        f = r["fall_to_webhook"]
        lines.append(
            f"| fall-to-webhook latency, median / worst of {f['falls']} | {f['median_s']:.2f} / "
            f"{f['max_s']:.2f} s | ≤ {TARGET_FALL_S:.0f} s |"
        )
    if r.get("slipper"):
        lines += ["", *_cost_table(r)]
    return "\n".join(lines)


def _cost_row(name: str, w: dict) -> str:
    walk = w["walking"]
    return (
        f"| {name} | {walk['mean']:.1%} ({walk['min']:.1%}–{walk['max']:.1%}) | {w['windows']} "
        f"| {w['median_s'] * 1000:.1f} ms | {w['p95_s'] * 1000:.1f} ms "
        f"| {w['read_s'] * 1000:.1f} / {w['analyse_s'] * 1000:.1f} / {w['write_s'] * 1000:.1f} ms "
        f"| {w['pipeline_s'] * 1000:.1f} ms ({w['pipeline_share']:.0%}) | {w['cpu_median_s'] * 1000:.1f} ms "
        f"| {residents_per_core(w):,.0f} | {w['load_average']:.1f} |"
    )


def residents_per_core(w: dict) -> float:
    """Residents one worker core keeps up with: 10 minutes over the worker CPU time of a window."""
    return WINDOW_S / max(w["cpu_median_s"], 1e-9)


def _cost_table(r: dict) -> list[str]:
    lines = [
        "Per 10-minute window, by board (medians unless p95; walking from the simulation's truth, mean and range "
        "over the windows; CPU of the worker process, not the database server's):",
        "",
        "| board | walking | windows | median | p95 | read / analyse / write | of which the pipeline (share) "
        "| worker CPU | residents per worker core | load average |",
        "|---|---|---|---|---|---|---|---|---|---|",
        _cost_row("clothing, two accelerometers (`mixed`)", r["per_window"]),
    ]
    for w in r["slipper"]:
        lines.append(_cost_row(f"slipper, IMU board, {w['walking_target']:.0%} walking", w))
    return lines
