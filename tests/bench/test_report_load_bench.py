"""``carewatch bench report-load`` on a tiny site: it serves, prints PDFs with real Chromium and measures."""

from __future__ import annotations

import shutil

import pytest

from carewatch.bench.report_load import markdown, run_report_load_bench


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
def test_report_load_bench_small():
    figures = run_report_load_bench(patients=2, clients=2, seconds=4.0, workers=1, unbounded=False)
    alone, loaded = figures["phases"]["alone"], figures["phases"]["one account at its limit"]
    assert alone["requests"] > 0 and alone["errors"] == 0 and alone["pdfs"] == 0
    assert loaded["requests"] > 0 and loaded["errors"] == 0 and loaded["pdf_errors"] == 0
    assert loaded["pdfs"] >= 1 and loaded["p99_ms"] >= loaded["p50_ms"] > 0
    assert "| one account at its limit |" in markdown(figures)
