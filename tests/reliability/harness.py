"""The site the load and fault tests run: PostgreSQL, ``carewatch serve``, gateways, boards, worker, dashboards.

What stands in for what (a 2-core machine cannot run 500 ``sim-device`` and
500 gateway processes):

* **boards** — ``loadgen.py`` processes, each encoding the radio frames of
  many boards with the ingest codec in real time (162 Hz, seeded loss and
  one-bit corruption), frames of all boards of a link interleaved as a base
  station hears them.  The samples are simulator recordings (a bank of
  scenarios incl. falls; each board plays one, looped, from its own
  offset) so the worker analyses realistic motion.
* **links** — one pseudo-terminal per base station (the kernel's tty layer
  between board and gateway, as with a USB radio dongle).
* **gateways** — real ``carewatch gateway --serial PTY --server URL
  --device-key KEY`` processes (one per link, with their journal/spool),
  forwarding binary batches over HTTP like remote gateways.
* **API** — real ``carewatch serve --workers 2`` (uvicorn) on a fresh
  PostgreSQL database; **worker** — real ``carewatch worker`` with short
  windows; **dashboards** — ``dashboard.py``, 20 keep-alive clients polling
  the patient list and 24-hour speed histories every 3 s like the dashboard; **relatives** —
  :class:`carewatch.alerts.listen.Receiver` HTTP servers verifying
  signatures.
"""

from __future__ import annotations

import collections
import json
import os
import sys
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import func, select, text

from carewatch.bench.net import free_port
from carewatch.calibration import repository as calibration_repo
from carewatch.devices import repository as devices_repo
from carewatch.devices.models import Device
from carewatch.ingest import repository as ingest_repo
from carewatch.patients import repository as patients_repo
from carewatch.sim import simulate
from carewatch.store.db import Database

HERE = Path(__file__).resolve().parent
PY = sys.executable
PEPPER = "reliability-pepper"
FS = 162.0
FAR = (datetime(2000, 1, 1, tzinfo=UTC), datetime(2100, 1, 1, tzinfo=UTC))
BANK_SCENARIOS = ["mixed", "pacing", "lapping", "random", "direct", "sit", "fall", "mixed"]
FALL_BANK = BANK_SCENARIOS.index("fall")
RADIO_BASE = 0x00C0_0000
DASHBOARD_POLL_S = 3.0  # the dashboard's refresh (frontend/js/app.js POLL_MS)
DASHBOARDS = 20  # polling screens, each with its own nurse session


def wait_for(pred, timeout_s: float, what: str, interval_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def percentiles(values) -> dict:
    ms = np.asarray(values, dtype=float) * 1000
    if not len(ms):
        return {"n": 0}
    return {
        "n": len(ms),
        "p50_ms": round(float(np.percentile(ms, 50)), 1),
        "p99_ms": round(float(np.percentile(ms, 99)), 1),
        "max_ms": round(float(ms.max()), 1),
    }


@dataclass
class Site:
    url: str
    tmp: Path
    procs: object  # conftest.Procs
    boards: int = 500
    gateways: int = 4
    loadgens: int = 2
    duration_s: float = 60.0
    loss_rate: float = 0.002
    corrupt_rate: float = 0.002
    seed: int = 0
    worker_env: dict = field(default_factory=dict)
    subscribed: int = 10
    receiver_factory: object = None  # callable(secret) -> a Receiver (subclass); default Receiver
    api_port: int = 0
    t_start: float = 0.0

    # --- setup -----------------------------------------------------------------------------

    def env(self, **extra) -> dict:
        return {
            "DATABASE_URL": self.url,
            "CAREWATCH_SECRET_KEY": PEPPER,
            "CAREWATCH_DATA_DIR": str(self.tmp / "data"),
            "CAREWATCH_MIGRATE_ON_START": "false",
            "CAREWATCH_WEBHOOK_ALLOW_PRIVATE_TARGETS": "true",
            **extra,
        }

    def setup(self) -> None:
        from carewatch.accounts import service
        from carewatch.accounts.settings import AuthSettings
        from carewatch.webhooks.listen import Receiver
        from carewatch.webhooks.service import subscribe
        from carewatch.webhooks.settings import WebhookSettings

        t0 = time.perf_counter()
        rng = np.random.default_rng(self.seed)
        sims = [simulate(sc, seed=self.seed + i, duration_s=120) for i, sc in enumerate(BANK_SCENARIOS)]
        np.savez(
            self.tmp / "bank.npz",
            **{f"rec{i}": s.recording.samples.reshape(len(s.recording.samples), -1) for i, s in enumerate(sims)},
        )
        db = Database(self.url)
        self.board_specs = []
        now = datetime.now(UTC)
        self.receivers = []
        hooks = WebhookSettings(allow_private_targets=True)
        with db.write() as s:
            for b in range(self.boards):
                k = b % len(sims)
                rec = sims[k].recording
                radio_id = RADIO_BASE + b
                p = patients_repo.create_patient(s, f"Load patient {b:03d}")
                d = devices_repo.register_device(
                    s,
                    serial_number=f"LOAD-{b:03d}",
                    radio_id=radio_id,
                    n_sensors=2,
                    separation_m=rec.separation_m,
                    sampling_hz=rec.sampling_hz,
                )
                devices_repo.assign_device(s, d.id, p.id, now - timedelta(hours=1))
                calibration_repo.add_calibration(
                    s, d.id, sims[k].calibration.to_json(), effective_from=now - timedelta(hours=1)
                )
                self.board_specs.append(
                    {
                        "radio_id": radio_id,
                        "bank": k,
                        "offset": int(rng.integers(0, len(rec.samples))),
                        "seq0": int(rng.integers(0, 65536)),
                        "seed": self.seed * 100003 + b,
                        "patient": p.id,
                        "device": d.id,
                    }
                )
            _, self.gateway_key = ingest_repo.create_api_key(s, PEPPER.encode(), label="reliability gateways")
            self.password = "reliability harness passphrase"  # zxcvbn: not built from the username
            service.new_user(s, "reliability-nurse", self.password, "nurse", AuthSettings())
            fall_boards = [spec for spec in self.board_specs if spec["bank"] == FALL_BANK][: self.subscribed]
            for spec in fall_boards:
                receiver = (self.receiver_factory or Receiver)(None).start()
                self.procs.finalizers.append(receiver.stop)
                _, receiver.secret = subscribe(s, PEPPER.encode(), hooks, spec["patient"], receiver.url)
                receiver.patient = spec["patient"]
                self.receivers.append(receiver)
        db.dispose()
        self.setup_s = time.perf_counter() - t0

    # --- processes ---------------------------------------------------------------------------

    def start_api(self):
        self.api_port = self.api_port or free_port()
        self.api = self.procs.start(
            "api",
            [
                PY,
                "-m",
                "carewatch",
                "serve",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.api_port),
                "--workers",
                "2",
                "--log-level",
                "warning",
            ],
            env=self.env(),
        )
        wait_for(self._healthy, 60, "the API")
        return self.api

    def _healthy(self) -> bool:
        try:
            return httpx.get(f"http://127.0.0.1:{self.api_port}/healthz", timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    def warm_up(self) -> None:
        """A few requests of each kind before the load (imports, pools and caches of both uvicorn workers)."""
        headers = {"authorization": f"Bearer {self.token}"}
        with httpx.Client(base_url=f"http://127.0.0.1:{self.api_port}", headers=headers, timeout=30) as c:
            for i in range(8):
                for path in (
                    "/api/v1/patients",
                    f"/api/v1/patients/{self.board_specs[i]['patient']}/speed?resolution_s=60",
                ):
                    with httpx.Client(base_url=c.base_url, headers=headers, timeout=30) as fresh:  # new connection
                        assert fresh.get(path).status_code == 200

    def start_gateway(self, g: int):
        gw = self.procs.start(
            f"gateway{g}",
            [
                PY,
                "-m",
                "carewatch",
                "gateway",
                "--serial",
                str(self.tmp / f"link{g}"),
                "--server",
                f"http://127.0.0.1:{self.api_port}",
                "--device-key",
                self.gateway_key,
                "--spool",
                str(self.tmp / f"spool{g}"),
                "--flush-interval",
                "0.2",
            ],
            env=self.env(),
        )
        self.gw[g] = gw
        return gw

    def start_worker(self, n: int = 0):
        env = self.env(**self.worker_env)
        return self.procs.start(f"worker{n}", [PY, "-m", "carewatch", "worker", "--worker-id", f"rel-{n}"], env=env)

    def start(self, *, worker: bool) -> None:
        self.start_api()
        self.tokens = [
            httpx.post(
                f"http://127.0.0.1:{self.api_port}/api/v1/auth/token",
                timeout=30,
                json={"username": "reliability-nurse", "password": self.password},
            ).json()["access_token"]
            for _ in range(DASHBOARDS)
        ]  # one session per screen
        self.token = self.tokens[0]
        self.warm_up()
        links = [
            {"path": str(self.tmp / f"link{g}"), "boards": self.board_specs[g :: self.gateways]}
            for g in range(self.gateways)
        ]
        self.loadgen_cfg = []
        for j in range(self.loadgens):
            cfg = {
                "bank": str(self.tmp / "bank.npz"),
                "links": links[j :: self.loadgens],
                "duration_s": self.duration_s,
                "loss_rate": self.loss_rate,
                "corrupt_rate": self.corrupt_rate,
                "report": str(self.tmp / f"sent{j}.npz"),
                "ready": str(self.tmp / f"ready{j}"),
            }
            (self.tmp / f"loadgen{j}.json").write_text(json.dumps(cfg))
            self.loadgen_cfg.append(cfg)
        self.gw = {}
        for g in range(self.gateways):  # gateways first: they wait for their link to appear (reconnect with backoff)
            self.start_gateway(g)
        self.worker = self.start_worker() if worker else None
        self.lg = [
            self.procs.start(f"loadgen{j}", [PY, str(HERE / "loadgen.py"), str(self.tmp / f"loadgen{j}.json")])
            for j in range(self.loadgens)
        ]
        wait_for(lambda: all(Path(c["ready"]).exists() for c in self.loadgen_cfg), 60, "load generators ready")
        self.t_start = time.time()
        dash = {
            "port": self.api_port,
            "tokens": self.tokens,
            "patients": [b["patient"] for b in self.board_specs[:20]],
            "clients": DASHBOARDS,
            "interval_s": DASHBOARD_POLL_S,
            "timeout_s": 10.0,
            "duration_s": self.duration_s + 600,
            "out": str(self.tmp / "dashboard.json"),
        }
        (self.tmp / "dashboard_cfg.json").write_text(json.dumps(dash))
        self.dash = self.procs.start(
            "dashboard", [PY, str(HERE / "dashboard.py"), str(self.tmp / "dashboard_cfg.json")]
        )

    # --- measurements -----------------------------------------------------------------------

    def cpu_seconds(self) -> dict:
        """CPU seconds (user + system) so far of each started process group, by name (live processes only)."""
        tick = os.sysconf("SC_CLK_TCK")
        groups = {p.pid: p.name for p in self.procs.procs}
        out: dict[str, float] = {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                fields = open(f"/proc/{entry}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            pgid = int(fields[2])
            if pgid in groups:
                name = groups[pgid].rstrip("0123456789")
                out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
        return {k: round(v, 1) for k, v in sorted(out.items())}

    def stored_total(self) -> int:
        db = Database(self.url)
        try:
            with db.session() as s:
                return int(s.scalar(select(func.coalesce(func.sum(Device.frames_stored), 0))))
        finally:
            db.dispose()

    def sent(self) -> tuple[dict, dict]:
        intact, summaries = {}, []
        for cfg in self.loadgen_cfg:
            with np.load(cfg["report"]) as f:
                summaries.append(json.loads(str(f["summary"])))
                intact.update({int(k[1:]): f[k] for k in f.files if k != "summary"})
        return intact, summaries

    def wait_reports(self, timeout_s: float) -> None:
        wait_for(
            lambda: all(Path(c["report"]).exists() for c in self.loadgen_cfg), timeout_s, "load generator reports", 0.5
        )

    def stop_dashboard(self) -> list:
        self.procs.stop(self.dash, 20)
        return json.loads((self.tmp / "dashboard.json").read_text())

    def verify_frames(self, intact: dict) -> dict:
        """Every intact frame stored exactly once, with its counts; nothing else stored."""
        bank = np.load(self.tmp / "bank.npz")
        bank = [bank[f"rec{i}"] for i in range(len(bank.files))]
        db = Database(self.url)
        problems, n_frames, chunks = [], 0, 0
        try:
            with db.session() as s:
                for spec in self.board_specs:
                    frames = ingest_repo.load_frames(s, spec["device"], *FAR)
                    want = intact[spec["radio_id"]]
                    seq = frames.seq
                    idx = seq - seq[0] + (int(seq[0]) - spec["seq0"]) % 65536 if len(seq) else seq
                    n_frames += len(seq)
                    if len(seq) and not np.all(np.diff(seq) > 0):
                        problems.append(
                            f"board {spec['radio_id']:#x}: sequence numbers not strictly increasing (duplicates)"
                        )
                    elif not np.array_equal(idx, want):
                        missing, extra = np.setdiff1d(want, idx), np.setdiff1d(idx, want)
                        problems.append(
                            f"board {spec['radio_id']:#x}: stored {len(idx)}, intact {len(want)}, "
                            f"missing {len(missing)} {missing[:5]}, extra {len(extra)} {extra[:5]}"
                        )
                    else:
                        rec = bank[spec["bank"]]
                        expect = rec[(spec["offset"] + want) % len(rec)]
                        if not np.array_equal(frames.counts.reshape(len(seq), -1), expect):
                            problems.append(f"board {spec['radio_id']:#x}: counts differ")
                chunks = int(s.scalar(text("SELECT count(*) FROM frame_chunks")))
                dup_chunks = int(
                    s.scalar(
                        text(
                            "SELECT count(*) FROM (SELECT device_id, start_seq FROM frame_chunks "
                            "GROUP BY 1, 2 HAVING count(*) > 1) d"
                        )
                    )
                )
        finally:
            db.dispose()
        return {"problems": problems, "frames": n_frames, "chunks": chunks, "duplicate_chunks": dup_chunks}

    def dashboard_figures(self, records: list, since: float = 0.0) -> dict:
        out = {}
        for kind in ("patients", "speed"):
            rows = [r for r in records if r[1] == kind and r[0] >= since]
            ok = [r[3] for r in rows if r[2] == 200]
            failed = collections.Counter(str(r[2]) for r in rows if r[2] != 200)
            out[kind] = {
                **percentiles([r[3] for r in rows]),
                "errors": len(rows) - len(ok),
                "error_statuses": dict(failed),
                "over_1s": sum(1 for r in rows if r[3] > 1.0),
            }
        return out
