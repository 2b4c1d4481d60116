"""Rate limits: admit a use of a costly request, or refuse it with when to come back.

A limit counts the uses it admitted over a sliding window (``window_s``): at most ``limit`` of them in any
such span.  The uses are rows in the database, so every API process counts the same ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy.orm import Session

from carewatch.errors import ThrottledError
from carewatch.limits import repository
from carewatch.limits.enums import LimitKind, LimitScope
from carewatch.limits.settings import LimitSettings


@dataclass(frozen=True)
class Rule:
    """At most ``limit`` uses of ``bucket`` in any ``window_s``; ``what`` names them in a refusal."""

    bucket: str
    limit: int
    window_s: float
    what: str


WORDS: dict[LimitKind, str] = {LimitKind.REPORT_PDF: "PDF reports", LimitKind.WEBHOOK_TEST: "test messages"}


def rules_for(settings: LimitSettings, kind: LimitKind, *, user_id: int, patient_id: int) -> list[Rule]:
    """The per-user and the per-patient limit of ``kind``."""
    per_user, per_patient = {
        LimitKind.REPORT_PDF: (settings.report_pdf_per_user, settings.report_pdf_per_patient),
        LimitKind.WEBHOOK_TEST: (settings.webhook_test_per_user, settings.webhook_test_per_patient),
    }[kind]
    words = WORDS[kind]
    return [
        Rule(f"{kind}:{LimitScope.USER}:{user_id}", per_user, settings.window_s, f"{words} from your account"),
        Rule(f"{kind}:{LimitScope.PATIENT}:{patient_id}", per_patient, settings.window_s, f"{words} of this patient"),
    ]


def _wait(seconds: float) -> str:
    n = max(1, math.ceil(seconds))
    return f"{n} second{'' if n == 1 else 's'}"


def take(session: Session, *, rules: Sequence[Rule], now: datetime) -> None:
    """Count one use against every rule, in the caller's transaction (the caller commits), or against none:
    :class:`ThrottledError` when a rule has no use left, with the wait until every rule has one."""
    for rule in sorted(rules, key=lambda r: r.bucket):  # one order: two requests never wait for each other
        repository.lock_bucket(session, rule.bucket)
    waits: list[tuple[float, Rule]] = []
    for rule in rules:
        since = now - timedelta(seconds=rule.window_s)  # a use exactly one window old has left it
        repository.forget_until(session, rule.bucket, since)
        hits = repository.hits_after(session, rule.bucket, since)
        if len(hits) >= rule.limit:
            frees_at = hits[len(hits) - rule.limit] + timedelta(seconds=rule.window_s)
            waits.append(((frees_at - now).total_seconds(), rule))
    if waits:
        wait_s, rule = max(waits, key=lambda w: w[0])
        raise ThrottledError(
            f"too many {rule.what}: {rule.limit} in {rule.window_s:g} s; try again in {_wait(wait_s)}",
            retry_after_s=max(1, math.ceil(wait_s)),
        )
    for rule in rules:
        repository.add_hit(session, rule.bucket, now)
