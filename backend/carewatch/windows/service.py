"""Analysis windows as other domains change them: re-queue a board's windows when what they were
analysed with changed (a new calibration, a corrected assignment).

The functions work inside their caller's transaction.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from carewatch.store.models import utcnow
from carewatch.windows import repository as windows_repo


def requeue_windows(session: Session, *, device_id: int, since: datetime) -> int:
    """Re-queue the board's windows ending after ``since``, ready now (a running analysis does not close one)."""
    return windows_repo.requeue_windows(session, device_id, since, utcnow())
