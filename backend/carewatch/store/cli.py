"""``carewatch db …``, ``carewatch device add`` and ``carewatch apikey create``."""

from __future__ import annotations

import argparse
import os
import socket
import sys
from datetime import timedelta

from pydantic import ValidationError

from carewatch.devices import repository as devices_repo
from carewatch.devices import service as devices_service
from carewatch.devices.schemas import DeviceCreate
from carewatch.errors import ConflictError, InputError
from carewatch.settings import get_settings
from carewatch.store import migrate
from carewatch.store.db import Database
from carewatch.store.models import utcnow
from carewatch.worker import retention


def _url(args: argparse.Namespace) -> str:
    return args.database or get_settings().database_url


def _add_database_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--database", metavar="URL", help="database URL (default: DATABASE_URL or the SQLite file)")


def _db_upgrade(args: argparse.Namespace) -> int:
    migrate.upgrade(_url(args), args.revision)
    return 0


def _db_downgrade(args: argparse.Namespace) -> int:
    migrate.downgrade(_url(args), args.revision)
    return 0


def _db_status(args: argparse.Namespace) -> int:
    url = _url(args)
    print("current" if migrate.is_current(url) else "needs upgrade")
    return 0


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _db_purge(args: argparse.Namespace) -> int:
    settings = get_settings()
    days = args.days if args.days is not None else settings.retention_days
    now = utcnow()
    db = Database(_url(args))
    try:
        outcome = retention.purge(
            db,
            owner=f"cli@{socket.gethostname()}:{os.getpid()}",
            older_than=now - timedelta(days=days),
            every_s=0,
            batch=settings.worker.purge_batch,
            now=now,
        )
    finally:
        db.dispose()
    if outcome is None:
        print("error: a worker is purging now (it holds the purge task's lease); try again later", file=sys.stderr)
        return 1
    print(
        f"purged {_count(outcome.chunks_deleted, 'analysed chunk')} and "
        f"{_count(outcome.sessions_deleted, 'login session')} older than {_count(days, 'day')}"
    )
    if not outcome.complete:
        print("error: the purge task's lease was lost; the worker that took it carries on", file=sys.stderr)
        return 1
    return 0


def _device_add(args: argparse.Namespace) -> int:
    try:
        new = DeviceCreate(
            serial_number=args.serial,
            radio_id=args.radio_id,
            n_sensors=args.sensors,
            separation_m=args.separation_m,
            sampling_hz=args.sampling_hz,
        )
    except ValidationError as exc:
        error = exc.errors()[0]
        raise InputError(error["msg"], field="--" + str(error["loc"][0]).replace("_", "-")) from exc
    db = Database(_url(args))
    try:
        with db.write() as s:
            device = devices_service.register_device(s, new=new)
            line = f"device {device.id} serial {device.serial_number} radio-id {device.radio_id}"
            if args.with_key:
                key = devices_service.new_key(s, pepper=get_settings().pepper, label=args.serial, device_id=device.id)
                line += f" api-key {key.secret}"
    except ConflictError as exc:
        raise InputError("serial number or radio id already registered", field="--serial/--radio-id") from exc
    finally:
        db.dispose()
    print(line)
    return 0


def _apikey_create(args: argparse.Namespace) -> int:
    db = Database(_url(args))
    try:
        with db.write() as s:
            device_id = None
            if args.device:
                device = devices_repo.device_by_serial(s, args.device)
                if device is None:
                    raise InputError(f"no device with serial number {args.device!r}", field="--device")
                device_id = device.id
            key = devices_service.new_key(s, pepper=get_settings().pepper, label=args.label, device_id=device_id)
    finally:
        db.dispose()
    print(key.secret)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    db = subparsers.add_parser("db", help="database migrations and retention")
    sub = db.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    p = sub.add_parser("upgrade", help="apply migrations")
    p.add_argument("revision", nargs="?", default="head")
    _add_database_option(p)
    p.set_defaults(func=_db_upgrade)
    p = sub.add_parser("downgrade", help="revert migrations down to REVISION")
    p.add_argument("revision")
    _add_database_option(p)
    p.set_defaults(func=_db_downgrade)
    p = sub.add_parser("status", help="say whether migrations are current")
    _add_database_option(p)
    p.set_defaults(func=_db_status)
    p = sub.add_parser("purge", help="delete analysed raw frames older than the retention period")
    p.add_argument("--days", type=int, help="retention in days (default: CAREWATCH_RETENTION_DAYS)")
    _add_database_option(p)
    p.set_defaults(func=_db_purge)

    dev = subparsers.add_parser("device", help="register boards")
    dsub = dev.add_subparsers(dest="device_command", metavar="ACTION", required=True)
    p = dsub.add_parser("add", help="register a board")
    p.add_argument("--serial", required=True)
    p.add_argument("--radio-id", type=int, required=True, help="the 32-bit id the board transmits")
    p.add_argument("--sensors", type=int, choices=(1, 2), default=2)
    p.add_argument("--separation-m", type=float)
    p.add_argument("--sampling-hz", type=float, default=162.0)
    p.add_argument("--with-key", action="store_true", help="also create a device API key and print it")
    _add_database_option(p)
    p.set_defaults(func=_device_add)

    key = subparsers.add_parser("apikey", help="ingest API keys")
    ksub = key.add_subparsers(dest="apikey_command", metavar="ACTION", required=True)
    p = ksub.add_parser("create", help="create a gateway key (or a device key with --device) and print it")
    p.add_argument("--device", metavar="SERIAL")
    p.add_argument("--label", default="gateway")
    _add_database_option(p)
    p.set_defaults(func=_apikey_create)
