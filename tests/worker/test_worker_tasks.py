"""The worker's periodic tasks: the retention purge, run by one worker per period."""

from __future__ import annotations

import threading
from datetime import timedelta

import numpy as np
from sqlalchemy import func, select, update

from carewatch.accounts import repository as accounts_repo
from carewatch.devices import repository as devices_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.ingest.models import FrameChunk
from carewatch.store.models import utcnow
from carewatch.worker import repository as worker_repo
from carewatch.worker.loop import Worker
from carewatch.worker.models import WorkerTask
from tests.support.worker import PEPPER, fast_settings, hook_settings


def _board_with_chunks(db, now):
    """A board with 40 one-second chunks: 30 days + 10 h old (analysed or not) and from today."""
    with db.write() as s:
        device = devices_repo.register_device(s, serial_number="RET", radio_id=77, separation_m=0.1).id
    counts = np.full((162, 6), 512, np.int16)
    old = now - timedelta(days=30, hours=10)
    with db.write() as s:
        ingest_repo.ingest_runs(
            s, {device: [ingest_repo.FrameRun(i * 162, old + timedelta(seconds=i), counts) for i in range(30)]}
        )
        ingest_repo.ingest_runs(
            s,
            {
                device: [
                    ingest_repo.FrameRun((100 + i) * 162, now - timedelta(seconds=60 - i), counts) for i in range(10)
                ]
            },
        )
        ids = list(s.scalars(select(FrameChunk.id).order_by(FrameChunk.start_seq)))
        # analysed: 25 of the old chunks and every new one; 5 old chunks still wait for their window
        s.execute(update(FrameChunk).where(FrameChunk.id.in_(ids[:25] + ids[30:])).values(analysed_at=now))
    return device


def _chunks(db):
    with db.session() as s:
        return s.scalar(select(func.count(FrameChunk.id)))


def test_purge_deletes_old_analysed_chunks_once_per_period(db):
    now = utcnow()
    _board_with_chunks(db, now)
    worker = Worker(db, PEPPER, fast_settings(purge_batch=10), hook_settings(), worker_id="a", retention_days=30)
    assert worker.purge(now) == 25  # in three transactions of at most 10 chunks
    assert _chunks(db) == 15  # the unanalysed old ones and today's stay
    assert worker.purge(now + timedelta(hours=1)) is None  # not due again before a day has passed
    other = Worker(db, PEPPER, fast_settings(), hook_settings(), worker_id="b", retention_days=30)
    assert other.purge(now + timedelta(hours=2)) is None  # nor for another worker: the period is shared
    with db.session() as s:
        task = s.get(WorkerTask, "purge")
        assert task.lease_owner is None and task.last_result["deleted"] == 25
    assert other.purge(now + timedelta(days=1, minutes=1)) == 0  # due again


def test_purge_is_not_run_while_another_worker_holds_it(db):
    now = utcnow()
    _board_with_chunks(db, now)
    with db.write() as s:  # worker "a" is in the middle of a purge
        assert worker_repo.take_task(s, "purge", "a", every_s=86400, lease_s=300, now=now)
    b = Worker(db, PEPPER, fast_settings(), hook_settings(), worker_id="b", retention_days=30)
    assert b.purge(now) is None and _chunks(db) == 40
    assert b.purge(now + timedelta(seconds=301)) == 25  # "a" died: its lease expired


def test_purge_runs_in_the_loop_and_can_be_switched_off(db):
    now = utcnow()
    _board_with_chunks(db, now)
    off = Worker(db, PEPPER, fast_settings(purge_every_s=0), hook_settings(), retention_days=30)
    assert off.purge() is None and _chunks(db) == 40
    worker = Worker(db, PEPPER, fast_settings(), hook_settings(), retention_days=30)
    stop = threading.Event()
    thread = threading.Thread(target=worker.run, args=(stop,))
    thread.start()
    try:
        deadline = now + timedelta(seconds=20)
        while _chunks(db) != 15 and utcnow() < deadline:
            stop.wait(0.05)
    finally:
        stop.set()
        thread.join(30)
    assert _chunks(db) == 15


def test_concurrent_workers_purge_once(db):
    now = utcnow()
    _board_with_chunks(db, now)
    workers = [
        Worker(db, PEPPER, fast_settings(purge_batch=7), hook_settings(), worker_id=f"w{i}", retention_days=30)
        for i in range(4)
    ]
    results = [None] * len(workers)
    go = threading.Barrier(len(workers))

    def run(i):
        go.wait()
        results[i] = workers[i].purge(now)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(workers))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert next(r for r in results if r is not None) == 25 and results.count(None) == len(workers) - 1
    assert _chunks(db) == 15


def test_purge_prunes_sessions_and_login_attempts_past_retention(db):
    from carewatch.accounts.models import LoginAttempt, UserSession

    now = utcnow()
    with db.write() as s:
        uid = accounts_repo.create_user(s, "old.timer", "x", "nurse").id
        for token, expires in (("expired-long-ago", now - timedelta(days=40)), ("live", now + timedelta(hours=1))):
            accounts_repo.create_session(s, uid, token, "bearer", expires)
        accounts_repo.record_login_attempt(s, "old.timer", "10.0.0.1", False, now - timedelta(days=31))
        accounts_repo.record_login_attempt(s, "old.timer", "10.0.0.1", True, now - timedelta(days=2))
    worker = Worker(db, PEPPER, fast_settings(), hook_settings(), worker_id="p", retention_days=30)
    worker.purge(now)
    with db.session() as s:
        assert [r.token_hash for r in s.scalars(select(UserSession))] == ["live"]
        assert [a.success for a in s.scalars(select(LoginAttempt))] == [True]  # the recent one stays
        assert s.get(WorkerTask, "purge").last_result["sessions_deleted"] == 1


def test_db_purge_command_runs_the_workers_purge_and_yields_to_a_worker_holding_it(db, capsys):
    from carewatch.accounts.models import UserSession
    from carewatch.cli import main

    now = utcnow()
    _board_with_chunks(db, now)
    with db.write() as s:
        uid = accounts_repo.create_user(s, "old.timer", "x", "nurse").id
        accounts_repo.create_session(s, uid, "expired-long-ago", "bearer", now - timedelta(days=40))
        assert worker_repo.take_task(s, "purge", "busy-worker", every_s=86400, lease_s=300, now=now)
    assert main(["db", "purge", "--database", db.url, "--days", "30"]) == 1
    assert "a worker is purging now" in capsys.readouterr().err and _chunks(db) == 40
    with db.write() as s:
        worker_repo.release_task(s, "purge", "busy-worker")
    assert main(["db", "purge", "--database", db.url, "--days", "30"]) == 0
    assert "purged 25 analysed chunks and 1 login session older than 30 days" in capsys.readouterr().out
    with db.session() as s:
        assert _chunks(db) == 15 and not list(s.scalars(select(UserSession)))
        task = s.get(WorkerTask, "purge")
        assert task.last_result["deleted"] == 25 and task.lease_owner is None
    worker = Worker(db, PEPPER, fast_settings(), hook_settings(), worker_id="w", retention_days=30)
    assert worker.purge(now + timedelta(hours=1)) is None  # the command's run counts as the day's purge
