"""Seeded data and a real uvicorn for the dashboard benchmark and the dashboard browser tests.

``seed(url, ...)`` fills a migrated database with users of each role,
``n_patients`` patients with a board each, synthetic analysis results
(10-minute windows with 1 Hz speed and per-minute statistics, bouts with
trajectories of each travel pattern, daily summaries) and some alerts —
written straight through the storage models, so seeding a week for a few
patients takes seconds, not a pipeline run.  ``Server`` runs the app in a
uvicorn subprocess on a free 127.0.0.1 port.
"""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import httpx
from sqlalchemy import insert, update
from sqlalchemy.orm import Session

from carewatch.accounts import repository as accounts_repo
from carewatch.accounts.settings import AuthSettings
from carewatch.alerts.models import Alert, AlertAudit
from carewatch.bench.net import free_port
from carewatch.bench.seedrows import WINDOW_S, done_window, window_result
from carewatch.calibration import repository as calibration_repo
from carewatch.devices.models import Device, DeviceAssignment
from carewatch.patients import repository as patients_repo
from carewatch.patients.models import Patient
from carewatch.signal.boards import PAIR
from carewatch.store import migrate
from carewatch.store.db import Database
from carewatch.windows.models import AnalysisWindow, Bout, DailySummary, WindowResult

CHROMIUM = "/usr/bin/chromium"  # Debian's
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
PASSWORD = "correct horse battery"
PATTERNS = ("direct", "pacing", "lapping", "random")
NAMES = [
    "Agnes Miller",
    "Bernard Cole",
    "Clara Diaz",
    "Dieter Braun",
    "Edith Park",
    "Frank Osei",
    "Greta Lind",
    "Hamid Rahimi",
    "Irene Novak",
    "Jonas Berg",
    "Karin Wolf",
    "Luis Moreno",
    "Maria Rossi",
    "Nils Holm",
    "Olga Petrova",
    "Paul Martin",
    "Queenie Adams",
    "Rosa Klein",
    "Stefan Meyer",
    "Teresa Silva",
]


@dataclass
class Seeded:
    patient_ids: list[int] = field(default_factory=list)
    device_ids: list[int] = field(default_factory=list)
    spare_device_id: int | None = None
    spare_radio_id: int | None = None
    open_alert_ids: list[int] = field(default_factory=list)
    relative_patient_id: int | None = None
    users: dict[str, str] = field(default_factory=dict)  # username -> role


def _path(pattern: str, duration_s: float, speed: float, rng: random.Random) -> dict:
    """A decimated (4 Hz) trajectory of a travel pattern, metres in the world frame."""
    n = max(2, int(duration_s * 4))
    t = [i / 4 for i in range(n)]
    xs, ys = [], []
    x = y = 0.0
    heading = rng.uniform(0, 2 * math.pi)
    for i, ti in enumerate(t):
        d = speed * ti
        if pattern == "direct":  # along a corridor and back at its end (homes are small)
            leg = 7.0
            k = d % (2 * leg)
            s = k if k < leg else 2 * leg - k
            x, y = s * math.cos(heading), s * math.sin(heading)
        elif pattern == "pacing":
            leg = 3.5
            k = d % (2 * leg)
            s = k if k < leg else 2 * leg - k
            x, y = s * math.cos(heading) + 0.15 * math.sin(d), s * math.sin(heading) + 0.15 * math.cos(d)
        elif pattern == "lapping":
            r = 1.8
            a = d / r
            x, y = r * math.cos(a + heading) - r * math.cos(heading), r * math.sin(a + heading) - r * math.sin(heading)
        else:
            if i:
                heading += rng.gauss(0, 0.35)
                x, y = x + speed / 4 * math.cos(heading), y + speed / 4 * math.sin(heading)
                if abs(x) > 3 or abs(y) > 3:  # walls of a 6 m room
                    heading += math.pi
                    x, y = max(-3.0, min(3.0, x)), max(-3.0, min(3.0, y))
        xs.append(round(x, 3))
        ys.append(round(y, 3))
    return {"t": t, "x": xs, "y": ys}


def _windows(
    patient_id: int,
    device_id: int,
    tz: str,
    first: datetime,
    last: datetime,
    rng: random.Random,
    night: tuple[int, int] = (22, 7),
):
    """Rows of analysis windows, results and bouts over ``[first, last)`` on the 10-minute grid."""
    zone = ZoneInfo(tz)
    windows, results, bouts = [], [], []
    t = first
    while t < last:
        local = t.astimezone(zone)
        is_night = local.hour >= night[0] or local.hour < night[1]
        speed = [0.0] * WINDOW_S
        wbouts: list[dict[str, Any]] = []
        n_bouts = rng.choices([0, 1, 2], weights=[6, 3, 1] if is_night else [2, 4, 2])[0]
        for _ in range(n_bouts):
            dur = rng.randint(15, 120)
            s0 = rng.randint(0, WINDOW_S - dur - 1)
            v = rng.uniform(0.35, 0.95)
            for k in range(s0, s0 + dur):
                ramp = min(1.0, (k - s0) / 4, (s0 + dur - k) / 4)
                speed[k] = round(max(0.0, v * ramp + rng.gauss(0, 0.04)), 3)
            pattern = rng.choice(PATTERNS)
            wbouts.append(
                {
                    "start_at": t + timedelta(seconds=s0),
                    "end_at": t + timedelta(seconds=s0 + dur),
                    "mean_speed_mps": v,
                    "distance_m": v * dur,
                    "pattern": pattern,
                    "confidence": round(rng.uniform(0.55, 0.95), 2),
                    "heading_source": "pair",
                    "path": _path(pattern, dur, v, rng),
                }
            )
        minutes = []
        for m in range(10):
            part = speed[m * 60 : (m + 1) * 60]
            mov = sum(1 for s in part if s > 0.1)
            dist = sum(part)
            minutes.append(
                {
                    "t": t.timestamp() + m * 60,
                    "covered_s": 60.0,
                    "moving_s": float(mov),
                    "still_s": 60.0 - mov,
                    "distance_m": round(dist, 2),
                    "mean_speed_mps": round(dist / 60, 3),
                    "max_speed_mps": max(part),
                }
            )
        active = sum(1 for s in speed if s > 0.1)
        pattern_s: dict[str, float] = {}
        for b in wbouts:
            pattern_s[b["pattern"]] = pattern_s.get(b["pattern"], 0.0) + (b["end_at"] - b["start_at"]).total_seconds()
        windows.append(done_window(device_id=device_id, patient_id=patient_id, start_at=t))
        results.append(
            window_result(
                patient_id=patient_id,
                start_at=t,
                zone=zone,
                speed_1hz_mps=speed,
                minutes=minutes,
                active_s=active,
                distance_m=sum(speed),
                n_bouts=len(wbouts),
                night_active_s=active if is_night else 0,
                pattern_s=pattern_s,
            )
        )
        bouts.append(wbouts)
        t += timedelta(seconds=WINDOW_S)
    return windows, results, bouts


def seed(
    url: str,
    *,
    n_patients: int = 20,
    week_patients: int = 2,
    day_hours: float = 24,
    seed_value: int = 7,
    now: datetime | None = None,
) -> Seeded:
    """Fill a freshly migrated database (see the module docstring)."""
    from carewatch.accounts.service import hash_password

    rng = random.Random(seed_value)
    now = now or datetime.now(UTC)
    grid_end = datetime.fromtimestamp(math.floor(now.timestamp() / WINDOW_S) * WINDOW_S, UTC)
    out = Seeded()
    db = Database(url)
    try:
        with db.write_session() as s:
            pw = hash_password(PASSWORD, AuthSettings())
            for username, role, name in [
                ("admin", "admin", "Ada Admin"),
                ("nurse", "nurse", "Nina Nurse"),
                ("relative", "relative", "Rita Relative"),
            ]:
                accounts_repo.create_user(s, username, pw, role, name)
                out.users[username] = role
            for i in range(n_patients):
                tz = "Europe/Berlin" if i % 2 == 0 else "UTC"
                p = Patient(
                    display_name=NAMES[i % len(NAMES)] + ("" if i < len(NAMES) else f" {i}"),
                    timezone=tz,
                    created_at=now - timedelta(days=30),
                )
                s.add(p)
                s.flush()
                patients_repo.set_profile(s, p.id, room=str(101 + i))
                d = Device(
                    serial_number=f"CW-{1000 + i}",
                    radio_id=5000 + i,
                    n_sensors=2,
                    separation_m=0.05,
                    sampling_hz=162.0,
                    last_frame_at=now - timedelta(seconds=15 + i),
                    frames_stored=1000,
                    frames_duplicate=0,
                    frames_rejected=0,
                    crc_errors=0,
                )
                if i == n_patients - 1:  # one patient whose board went quiet: stale, never "still"
                    d.last_frame_at = now - timedelta(hours=3)
                s.add(d)
                s.flush()
                s.add(DeviceAssignment(device_id=d.id, patient_id=p.id, start_at=now - timedelta(days=9)))
                # worn in clothing: the pair sees the trunk's heading, so the seeded bouts' shapes are what it measures
                calibration_repo.add_calibration(
                    s, d.id, PAIR.nominal_calibration(mount="body").to_json(), effective_from=now - timedelta(days=10)
                )
                out.patient_ids.append(p.id)
                out.device_ids.append(d.id)
            spare = Device(
                serial_number="CW-CAL-1",
                radio_id=7777,
                n_sensors=2,
                separation_m=0.05,
                sampling_hz=162.0,
                frames_stored=0,
                frames_duplicate=0,
                frames_rejected=0,
                crc_errors=0,
            )
            s.add(spare)
            s.flush()
            out.spare_device_id, out.spare_radio_id = spare.id, spare.radio_id
            relative = accounts_repo.user_by_username(s, "relative")
            assert relative is not None  # created above
            patients_repo.link_relative(s, out.patient_ids[1], relative.id, "daughter")
            out.relative_patient_id = out.patient_ids[1]
            s.commit()

        for i, (pid, did) in enumerate(zip(out.patient_ids, out.device_ids)):
            tz = "Europe/Berlin" if i % 2 == 0 else "UTC"
            span = timedelta(days=7) if i < week_patients else timedelta(hours=day_hours)
            end = grid_end - (timedelta(hours=3) if i == n_patients - 1 else timedelta(0))
            windows, results, bouts = _windows(pid, did, tz, end - span, end, rng)
            with db.write_session() as s:
                ids = (
                    [s.execute(insert(AnalysisWindow).returning(AnalysisWindow.id), w).scalar_one() for w in windows]
                    if len(windows) < 50
                    else _bulk_ids(s, windows)
                )
                s.execute(insert(WindowResult), [{**r, "window_id": w} for r, w in zip(results, ids)])
                rows = [{**b, "window_id": w, "patient_id": pid} for bs, w in zip(bouts, ids) for b in bs]
                if rows:
                    s.execute(insert(Bout), rows)
                days: dict[str, dict] = {}
                for r in results:
                    totals = days.setdefault(
                        r["local_day"],
                        {"active": 0.0, "still": 0.0, "cov": 0.0, "bouts": 0, "dist": 0.0, "night": 0.0, "pat": {}},
                    )
                    totals["active"] += r["active_s"]
                    totals["still"] += r["still_s"]
                    totals["cov"] += r["covered_s"]
                    totals["bouts"] += r["n_bouts"]
                    totals["dist"] += r["distance_m"]
                    totals["night"] += r["night_active_s"]
                    for k, v in r["pattern_s"].items():
                        totals["pat"][k] = totals["pat"].get(k, 0.0) + v / 60
                today = now.astimezone(ZoneInfo(tz)).date()
                for back in range(28):  # older days: plausible numbers, so the 4-week charts have a history
                    day = (today - timedelta(days=back)).isoformat()
                    if day not in days:
                        active_s = rng.uniform(60, 160) * 60
                        days[day] = {
                            "active": active_s,
                            "still": 86400 - active_s,
                            "cov": 86400.0,
                            "bouts": rng.randint(40, 120),
                            "dist": active_s * 0.6,
                            "night": rng.uniform(0, 20) * 60,
                            "pat": {p: round(rng.uniform(2, 30), 1) for p in PATTERNS},
                        }
                s.execute(
                    insert(DailySummary),
                    [
                        {
                            "patient_id": pid,
                            "day": k,
                            "active_min": v["active"] / 60,
                            "still_min": v["still"] / 60,
                            "covered_min": v["cov"] / 60,
                            "n_bouts": v["bouts"],
                            "distance_m": v["dist"],
                            "night_active_min": v["night"] / 60,
                            "pattern_min": {p: round(m, 2) for p, m in v["pat"].items()},
                        }
                        for k, v in days.items()
                    ],
                )
                s.commit()

        with db.write_session() as s:
            specs = [
                (0, "fall", "critical", "Possible fall at 14:02, lying afterwards", 20),
                (0, "wandering", "warning", "Pacing for 25 minutes", 90),
                (1, "night_activity", "warning", "Active at night: 18 minutes", 300),
                (1, "inactivity", "info", "No movement for 3 hours during the day", 600),
                (3, "sensor_offline", "warning", "Board sent nothing for 30 minutes", 200),
            ]
            for idx, kind, sev, summary, ago_min in specs:
                if idx >= len(out.patient_ids):
                    continue
                start = now - timedelta(minutes=ago_min)
                alert = open_alert(
                    s,
                    patient_id=out.patient_ids[idx],
                    kind=kind,
                    severity=sev,
                    summary=summary,
                    start_at=start,
                    end_at=start + timedelta(minutes=5),
                    evidence={"seed": True},
                )
                out.open_alert_ids.append(alert.id)
            s.commit()
    finally:
        db.dispose()
    return out


def open_alert(
    s: Session,
    *,
    patient_id: int,
    kind: str,
    severity: str,
    summary: str,
    start_at: datetime,
    end_at: datetime,
    evidence: dict[str, Any],
    incident_id: int | None = None,
) -> Alert:
    """An open alert raised at ``start_at`` with its "created" audit row, as the worker writes them: in the
    incident ``incident_id`` (the id of its first alert), else the first of an incident of its own."""
    alert = Alert(
        patient_id=patient_id,
        kind=kind,
        severity=severity,
        audience="relatives",
        status="open",
        start_at=start_at,
        end_at=end_at,
        summary=summary,
        evidence=evidence,
        notify=True,
        created_at=start_at,
        updated_at=start_at,
    )
    s.add(alert)
    s.flush()
    alert.incident_id = incident_id or alert.id
    s.add(AlertAudit(alert_id=alert.id, actor="system", action="created", details={"kind": kind}, at=start_at))
    return alert


def _bulk_ids(s, windows: list[dict]) -> list[int]:
    rows = s.execute(insert(AnalysisWindow).returning(AnalysisWindow.id, AnalysisWindow.start_at), windows).all()
    by_start = {r[1]: r[0] for r in rows}
    return [by_start[w["start_at"]] for w in windows]


class LiveBoards:
    """Boards that keep sending, as far as the server can tell: their last frame is renewed every second.

    The seed's frames are seconds old once a browser looks, which the live
    state rightly calls "no signal"; inside ``with LiveBoards(db, ids):`` those
    boards read as the gateway keeps them (still / walking).
    """

    def __init__(self, db: Database, device_ids: list[int]) -> None:
        self.db, self.device_ids = db, device_ids
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> LiveBoards:
        self._touch()
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(5)

    def _touch(self) -> None:
        with self.db.write_session() as s:
            s.execute(update(Device).where(Device.id.in_(self.device_ids)).values(last_frame_at=datetime.now(UTC)))
            s.commit()

    def _run(self) -> None:
        while not self.stop.wait(1.0):
            self._touch()


SERVER_SCRIPT = textwrap.dedent("""
    import sys, uvicorn
    from carewatch.api.app import create_app
    from carewatch.settings import Settings
    app = create_app(Settings())
    uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[1]), log_level="warning")
""")


class Server:
    """The CareWatch app under uvicorn in a subprocess, on a free port."""

    def __init__(self, data_dir: Path, url: str, env: dict | None = None) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        full = {
            **os.environ,
            "CAREWATCH_DATA_DIR": str(data_dir),
            "DATABASE_URL": url,
            "CAREWATCH_SECRET_KEY": "dashboard-test-secret",
            "CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS": "true",
            **(env or {}),
        }
        self.log = open(data_dir / "server.log", "w")  # noqa: SIM115 (closed by stop())
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SERVER_SCRIPT, str(self.port)],
            env=full,
            cwd=data_dir,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + 90  # importing the app takes 15 s on two cores at a load average of 8
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {(data_dir / 'server.log').read_text()[-3000:]}")
            try:
                if httpx.get(self.base + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError("server did not start")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()


def migrated_sqlite(tmp: Path) -> str:
    url = f"sqlite:///{tmp / 'carewatch.sqlite'}"
    migrate.upgrade(url)
    return url
