"""Device domain logic the router and the tests share."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy.orm import Session

from carewatch.alerts.service import withdraw_misattributed
from carewatch.alerts.settings import WebhookSettings
from carewatch.store import registry
from carewatch.store.models import utcnow


def changed_hands(session: Session, device_id: int, since: datetime, webhooks: WebhookSettings) -> tuple[int, int]:
    """After the board's assignments from ``since`` on changed (possibly back-dated): re-queue its windows
    from then on for who wore it, and withdraw the alerts raised meanwhile for someone who did not.

    Same transaction as the change.  Returns (windows re-queued, alerts withdrawn).
    """
    return (registry.requeue_windows(session, device_id, since, utcnow()),
            withdraw_misattributed(session, device_id, since, webhooks))
