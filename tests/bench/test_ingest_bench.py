"""``run_ingest_bench`` end to end on a small load (real uvicorn and gateway processes)."""

from __future__ import annotations

import pytest

from carewatch.bench.ingest import format_ingest_bench, run_ingest_bench


@pytest.mark.slow
def test_ingest_bench_small(tmp_path):
    result = run_ingest_bench(paths=["http-sqlite", "gateway-sqlite"], frames=40_000, boards=8, workdir=tmp_path)
    for path in ("http-sqlite", "gateway-sqlite"):
        r = result["paths"][path]
        assert r["stored"] == r["frames"] == 8 * 5000
        assert r["frames_per_s"] > 0 and r["storage_bytes_per_frame"] <= 4.0
    assert "gateway-sqlite" in format_ingest_bench(result)
