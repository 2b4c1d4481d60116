"""Rate limits on a real database with explicit times: a sliding window per bucket, all rules or none."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import func, select

from carewatch.errors import ThrottledError
from carewatch.limits import service
from carewatch.limits.enums import LimitKind
from carewatch.limits.models import RateHit
from carewatch.limits.settings import LimitSettings

T0 = datetime(2026, 12, 1, 10, 0, tzinfo=UTC)


def _take(db, rules, at):
    with db.write() as s:
        service.take(s, rules=rules, now=at)


def test_a_sliding_window_admits_the_limit_and_says_when_the_next_is_free(db):
    rules = service.rules_for(
        LimitSettings(report_pdf_per_user=2, window_s=60), LimitKind.REPORT_PDF, user_id=7, patient_id=3
    )
    _take(db, rules, T0)
    _take(db, rules, T0 + timedelta(seconds=20))
    with pytest.raises(ThrottledError) as refused:
        _take(db, rules, T0 + timedelta(seconds=30))
    assert refused.value.retry_after_s == 30  # the first use leaves the window at T0 + 60 s
    assert "PDF reports from your account: 2 in 60 s" in refused.value.detail
    _take(db, rules, T0 + timedelta(seconds=60))  # it has
    with pytest.raises(ThrottledError) as again:
        _take(db, rules, T0 + timedelta(seconds=61))
    assert again.value.retry_after_s == 19
    with db.session() as s:  # uses older than the window are forgotten
        assert s.scalar(select(func.count()).select_from(RateHit).where(RateHit.bucket == "report_pdf:user:7")) == 2


def test_a_use_counts_against_every_rule_or_none(db):
    settings = LimitSettings(webhook_test_per_user=5, webhook_test_per_patient=2)
    ann = service.rules_for(settings, LimitKind.WEBHOOK_TEST, user_id=1, patient_id=9)
    bob = service.rules_for(settings, LimitKind.WEBHOOK_TEST, user_id=2, patient_id=9)
    _take(db, ann, T0)
    _take(db, bob, T0 + timedelta(seconds=1))
    with pytest.raises(ThrottledError) as refused:  # the patient's two are used
        _take(db, ann, T0 + timedelta(seconds=2))
    assert "test messages of this patient" in refused.value.detail and refused.value.retry_after_s == 58
    other = service.rules_for(settings, LimitKind.WEBHOOK_TEST, user_id=1, patient_id=10)
    _take(db, other, T0 + timedelta(seconds=3))  # the refusal did not count against Ann's own five
    with db.session() as s:
        by_bucket = dict(s.execute(select(RateHit.bucket, func.count()).group_by(RateHit.bucket)).all())
    assert by_bucket == {
        "webhook_test:user:1": 2,
        "webhook_test:user:2": 1,
        "webhook_test:patient:9": 2,
        "webhook_test:patient:10": 1,
    }
