"""``carewatch worker`` and ``carewatch bench-worker``."""

from __future__ import annotations

import argparse
import faulthandler
import json
import logging
import signal
import sys
import threading
from pathlib import Path


def _worker(args: argparse.Namespace) -> int:
    from carewatch.settings import get_settings
    from carewatch.store import migrate
    from carewatch.store.db import Database
    from carewatch.worker.loop import Worker

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = get_settings()
    url = args.database or settings.database_url
    if settings.migrate_on_start:
        migrate.upgrade(url)
    db = Database(url)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)  # `kill -USR1`: where is it stuck?
    worker = Worker(
        db,
        settings.pepper,
        settings.worker,
        settings.webhooks,
        worker_id=args.worker_id,
        retention_days=settings.retention_days,
        alert_settings=settings.alerts,
    )
    logging.getLogger(__name__).info("worker %s on %s", worker.worker_id, db.engine.url.render_as_string())
    try:
        worker.run(stop, until_idle=args.until_idle)
    finally:
        db.dispose()
    return 0


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < value <= 0.4:
        raise argparse.ArgumentTypeError(f"walking fraction {text} must be above 0 and at most 0.4")
    return value


def _bench(args: argparse.Namespace) -> int:
    from carewatch.bench.worker import format_worker_bench, run_worker_bench

    figures = run_worker_bench(
        database_url=args.database,
        patients=args.patients,
        windows=args.windows,
        workers=tuple(args.workers),
        falls=args.falls,
        slipper=args.slipper,
        slipper_walking=tuple(args.walking),
    )
    print(format_worker_bench(figures))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2, default=float), encoding="utf-8")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    worker = subparsers.add_parser("worker", help="analyse recording windows, raise alerts, send webhooks")
    worker.add_argument("--database", metavar="URL", help="database URL (default: DATABASE_URL or the SQLite file)")
    worker.add_argument("--worker-id", help="unique name (default host:pid:random)")
    worker.add_argument("--until-idle", action="store_true", help="stop when no window is ready (no webhooks)")
    worker.set_defaults(func=_worker)

    bench = subparsers.add_parser("bench-worker", help="worker seconds per window, windows/s, fall-to-webhook latency")
    bench.add_argument("--database", metavar="URL", help="PostgreSQL admin URL (a scratch database is created)")
    bench.add_argument("--patients", type=int, default=8)
    bench.add_argument("--windows", type=int, default=6, help="10-minute windows per patient")
    bench.add_argument("--workers", type=int, nargs="+", default=[1, 4])
    bench.add_argument("--falls", type=int, default=3, help="simulated falls streamed for the latency figure")
    bench.add_argument(
        "--slipper",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also the per-window cost of IMU slipper boards on the foot (default: on)",
    )
    bench.add_argument(
        "--walking",
        type=_fraction,
        nargs="+",
        default=[0.05, 0.30],
        metavar="F",
        help="fractions of each window the slipper residents walk (default 0.05 0.30)",
    )
    bench.add_argument("--json")
    bench.set_defaults(func=_bench)
