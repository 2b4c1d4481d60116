"""The retention purge: analysed raw frames, and login sessions and attempts, older than the retention
period.  One runner at a time — a worker when the period is due, or ``carewatch db purge`` by hand —
holds the ``purge`` row of ``worker_tasks`` (a lease renewed between batches)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import datetime

from carewatch.accounts import repository as accounts_repo
from carewatch.ingest import repository as ingest_repo
from carewatch.store.db import Database
from carewatch.store.models import utcnow
from carewatch.worker import repository as worker_repo

log = logging.getLogger(__name__)

PURGE_TASK = "purge"
PURGE_LEASE_S = 300.0


@dataclass(frozen=True)
class PurgeOutcome:
    """What one purge deleted before ``older_than``; ``complete`` is False when its lease was lost
    (another runner carries on), and then the sessions were not pruned (``sessions_deleted`` 0)."""

    chunks_deleted: int
    sessions_deleted: int
    older_than: datetime
    complete: bool


def purge(
    db: Database, *, owner: str, older_than: datetime, every_s: float, batch: int, now: datetime
) -> PurgeOutcome | None:
    """Delete analysed chunks that ended before ``older_than``, ``batch`` per transaction, and in the last
    one the login sessions and attempts before it, if the task is due (last completed ``every_s`` before
    ``now``; 0: at once) and nobody else holds it; None otherwise.  A failure releases the lease."""
    with db.write() as session:
        if not worker_repo.take_task(session, PURGE_TASK, owner, every_s=every_s, lease_s=PURGE_LEASE_S, now=now):
            return None
    deleted = 0
    try:
        while True:
            with db.write() as session:
                n = ingest_repo.purge_analysed_frames(session, older_than, limit=batch)
                deleted += n
                if n < batch:
                    sessions = accounts_repo.purge_sessions(session, older_than)  # and login attempts
                    worker_repo.finish_task(
                        session,
                        PURGE_TASK,
                        owner,
                        now=utcnow(),
                        result={"deleted": deleted, "sessions_deleted": sessions, "older_than": older_than.isoformat()},
                    )
                    break
                if not worker_repo.renew_task(session, PURGE_TASK, owner, lease_s=PURGE_LEASE_S, now=utcnow()):
                    log.warning("purge lease lost after %d chunks", deleted)
                    return PurgeOutcome(deleted, 0, older_than, complete=False)
    except Exception:
        with db.write() as session:
            worker_repo.release_task(session, PURGE_TASK, owner)
        raise
    log.info("purged %d analysed chunks and %d login sessions older than %s", deleted, sessions, older_than.isoformat())
    return PurgeOutcome(deleted, sessions, older_than, complete=True)
