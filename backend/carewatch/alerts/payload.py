"""The JSON body of webhook messages (Standard Webhooks: ``type``, ``timestamp``, ``data``)."""

from __future__ import annotations

import json
from datetime import datetime

from carewatch.store.alert_models import Alert


def alert_data(alert: Alert, dashboard_url: str) -> dict:
    return {
        "id": f"alert_{alert.id}",
        "patient_id": alert.patient_id,
        "kind": alert.kind,
        "severity": alert.severity,
        "status": alert.status,
        "summary": alert.summary,
        "start_at": alert.start_at.isoformat(),
        "end_at": alert.end_at.isoformat(),
        "evidence": alert.evidence,
        "window_id": alert.window_id,
        "dashboard_url": f"{dashboard_url.rstrip('/')}/patients/{alert.patient_id}/alerts/{alert.id}",
    }


def body(event_type: str, data: dict, at: datetime) -> str:
    """Compact JSON, signed and sent byte for byte on every attempt."""
    return json.dumps({"type": event_type, "timestamp": at.isoformat(), "data": data}, separators=(",", ":"),
                      sort_keys=True, default=str)
