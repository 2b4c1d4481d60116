"""Webhook delivery: claim due rows, sign (Standard Webhooks), POST, log, reschedule.

Deliveries are rows, so a restart resumes the schedule where it was.  Each
attempt is one POST with headers ``webhook-id`` (the same on every retry),
``webhook-timestamp`` (of this attempt) and ``webhook-signature``
(``v1,`` + base64 HMAC-SHA256 of ``id.timestamp.body``).  A 2xx ends the
delivery; ``410 Gone`` disables the endpoint; anything else (including
timeouts and refused targets) schedules the next attempt after
``retry_schedule_s[attempts]`` ± jitter, until the schedule is exhausted.
An endpoint whose failures have lasted ``disable_after_s`` is disabled and
the admins are told with a ``webhook_disabled`` alert.
"""

from __future__ import annotations

import logging
import random
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timedelta

import httpx
from standardwebhooks import Webhook

from carewatch.alerts import secrets
from carewatch.alerts.settings import WebhookSettings
from carewatch.alerts.targets import check_target
from carewatch.behaviour.rules import Candidate
from carewatch.errors import InputError
from carewatch.store import alerts as store
from carewatch.store.alert_models import WebhookDelivery, WebhookSubscription
from carewatch.store.db import Database
from carewatch.store.models import utcnow

log = logging.getLogger(__name__)
USER_AGENT = "CareWatch-Webhooks/0.1"


def signed_headers(secrets_: str | list[str], message_id: str, at: datetime, body: str) -> dict[str, str]:
    """The three Standard Webhooks headers for one attempt: one signature per secret, space-separated
    (during a rotation's overlap the old and the new one, so receivers can switch at their own pace)."""
    keys = [secrets_] if isinstance(secrets_, str) else secrets_
    return {
        "webhook-id": message_id,
        "webhook-timestamp": str(int(at.timestamp())),
        "webhook-signature": " ".join(Webhook(key).sign(message_id, at, body) for key in keys),
        "content-type": "application/json",
        "user-agent": USER_AGENT,
    }


def next_delay_s(attempts_done: int, settings: WebhookSettings, rng: random.Random) -> float | None:
    """Delay before attempt ``attempts_done + 1``, jittered; None when the schedule is over."""
    schedule = settings.retry_schedule_s
    if attempts_done >= len(schedule):
        return None
    base = schedule[attempts_done]
    return base * (1.0 + rng.uniform(-settings.jitter_fraction, settings.jitter_fraction)) if base else 0.0


def signing_secrets(pepper: bytes, sub: WebhookSubscription, now: datetime) -> list[str]:
    """The subscription's secret, and the previous one while its rotation's overlap lasts."""
    keys = [secrets.decrypt(pepper, sub.secret_nonce, sub.secret_ciphertext)]
    if sub.previous_secret_ciphertext is not None and sub.previous_secret_expires_at is not None \
            and sub.previous_secret_expires_at > now:
        keys.append(secrets.decrypt(pepper, sub.previous_secret_nonce, sub.previous_secret_ciphertext))
    return keys


class Dispatcher:
    """Sends due deliveries from the database; safe to run in many processes at once."""

    def __init__(self, db: Database, pepper: bytes, settings: WebhookSettings | None = None,
                 worker_id: str = "dispatcher", rng: random.Random | None = None) -> None:
        self.db = db
        self.pepper = pepper
        self.settings = settings or WebhookSettings()
        self.worker_id = worker_id
        self.rng = rng or random.Random()
        self.client = httpx.Client(timeout=self.settings.timeout_s, follow_redirects=False,
                                   limits=httpx.Limits(max_connections=self.settings.concurrency))
        self.pool = ThreadPoolExecutor(self.settings.concurrency, thread_name_prefix="webhook")

    def close(self) -> None:
        self.pool.shutdown(wait=True)
        self.client.close()

    def run_once(self) -> int:
        """Send every delivery due now (one claim batch); returns how many were attempted."""
        with self.db.write() as s:
            claimed = [(d.id, d.subscription_id, d.message_id, d.body)
                       for d in store.claim_deliveries(s, utcnow(), self.settings.timeout_s + 30, self.settings.batch)]
            subs = {sid: s.get(WebhookSubscription, sid) for sid in {c[1] for c in claimed}}
            for sid, sub in list(subs.items()):  # whatever path revoked the owner's access: nothing more is sent
                if not store.owner_may_receive(s, sub):
                    store.disable_subscription(s, sub, "access revoked: its owner may no longer see the patient",
                                               utcnow())
                    del subs[sid]
            claimed = [c for c in claimed if c[1] in subs]
            targets = {sid: (sub.url, signing_secrets(self.pepper, sub, utcnow())) for sid, sub in subs.items()}
        # In parallel: one slow or hanging endpoint must not hold back the others' alerts.
        futures = [self.pool.submit(self._attempt, delivery_id, *targets[sub_id], message_id, body)
                   for delivery_id, sub_id, message_id, body in claimed]
        for future in futures:
            future.result()
        return len(claimed)

    def _attempt(self, delivery_id: int, url: str, keys: list[str], message_id: str, body: str) -> None:
        started = utcnow()
        t0 = time.perf_counter()
        status, error, head = None, None, None
        try:
            url = check_target(url, allow_private=self.settings.allow_private_targets)
            response = self.client.post(url, content=body.encode(), headers=signed_headers(keys, message_id,
                                                                                           started, body))
            status = response.status_code
            head = response.content[: self.settings.response_head_bytes].decode("utf-8", "replace")
        except InputError as exc:
            error = f"refused target: {exc}"
        except httpx.HTTPError as exc:
            error = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # noqa: BLE001 - whatever goes wrong, the attempt failed and is recorded
            log.exception("delivery %s: unexpected error", delivery_id)
            error = f"{type(exc).__name__}: {exc}"
        latency_ms = (time.perf_counter() - t0) * 1000.0
        self._record(delivery_id, started, latency_ms, status, error, head)

    def _record(self, delivery_id: int, started: datetime, latency_ms: float, status: int | None,
                error: str | None, head: str | None) -> None:
        from carewatch.alerts.service import raise_and_notify

        now = utcnow()
        with self.db.write() as s:
            d = s.get(WebhookDelivery, delivery_id)
            sub = s.get(WebhookSubscription, d.subscription_id)
            store.record_attempt(s, d, started_at=started, latency_ms=latency_ms, status_code=status, error=error,
                                 response_head=head, worker=self.worker_id)
            d.lease_until = None
            if d.status != "sending":  # cancelled meanwhile (endpoint disabled)
                return
            if status is not None and 200 <= status < 300:
                d.status, d.completed_at, d.next_attempt_at = "succeeded", now, None
                sub.failing_since = None
                return
            sub.failing_since = sub.failing_since or started
            reason = None
            if status == 410:
                reason = "endpoint answered 410 Gone"
            elif (now - sub.failing_since).total_seconds() >= self.settings.disable_after_s:
                reason = f"failing since {sub.failing_since.isoformat()}"
            if reason:
                d.status, d.completed_at = "failed", now
                store.disable_subscription(s, sub, reason, now)
                raise_and_notify(s, sub.patient_id, Candidate(
                    "webhook_disabled", "warning", now, now, f"Webhook {sub.url} disabled: {reason}",
                    {"subscription_id": sub.id, "url": sub.url, "reason": reason, "last_status": status,
                     "last_error": error}, audience="admins"), self.settings)
                return
            delay = next_delay_s(d.attempts, self.settings, self.rng)
            if delay is None:
                d.status, d.completed_at, d.next_attempt_at = "failed", now, None
            else:
                d.status, d.next_attempt_at = "pending", now + timedelta(seconds=delay)
