"""``carewatch bench dashboard``: it measures what it says in real Chromium and refuses bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from carewatch.bench.dashboard import DashboardBench, Timing, run_dashboard_bench
from carewatch.bench.dashboard_site import CHROMIUM
from carewatch.errors import InputError


def test_the_budget_verdict_is_the_median_of_the_runs():
    assert Timing("x", 1000.0, (400.0, 900.0, 3000.0)).within_budget is True
    assert Timing("x", 1000.0, (400.0, 1100.0, 3000.0)).within_budget is False
    assert Timing("x", None, (400.0,)).within_budget is None
    text = DashboardBench((Timing("Overview", 1000.0, (1200.0,)),), (300.0,), (1.0, 2.0, 3.0)).markdown()
    assert "| Overview | ≤ 1000 ms | 1200 ms | 1200 ms | 1200 ms | **no** |" in text


@pytest.mark.parametrize(("kwargs", "field"), [({"runs": 0}, "--runs"), ({"chromium": "/nonexistent"}, "--chromium")])
def test_bad_options_are_named(kwargs, field):
    with pytest.raises(InputError) as caught:
        run_dashboard_bench(**kwargs)
    assert caught.value.field == field


@pytest.mark.slow
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's chromium is not installed (.ci/run installs it)")
def test_one_run_measures_every_figure(tmp_path):
    out = tmp_path / "dashboard.json"
    done = subprocess.run(
        [sys.executable, "-m", "carewatch", "bench", "dashboard", "--runs", "1", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "run 1/1" in done.stderr  # progress
    rows = [line for line in done.stdout.splitlines() if line.startswith("| ")]
    assert len(rows) == 8  # the header row and the seven figures

    figures = json.loads(out.read_text())
    assert len(figures["timings"]) == 7
    for timing in figures["timings"]:
        assert len(timing["runs_ms"]) == 1 and 0 < timing["runs_ms"][0] < 60_000
