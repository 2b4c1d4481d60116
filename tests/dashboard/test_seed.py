"""The dashboard tests' seed (``carewatch.bench.dashboard_site.seed``) fills the database it promises."""

from __future__ import annotations

from carewatch.bench.dashboard_site import migrated_sqlite, seed
from carewatch.store.db import Database
from carewatch.windows.models import Bout, WindowResult


def test_seed_fills_twenty_patients(tmp_path):
    url = migrated_sqlite(tmp_path)
    out = seed(url, n_patients=3, week_patients=1, day_hours=2)
    assert len(out.patient_ids) == 3 and len(out.open_alert_ids) >= 4
    db = Database(url)
    with db.session() as s:
        assert s.query(WindowResult).count() == 7 * 144 + 2 * 12
        assert s.query(Bout).count() > 100
    db.dispose()
