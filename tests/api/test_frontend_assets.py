"""plotly.js as the dashboard loads it: the vendored cartesian bundle, gzipped for browsers that accept it."""

from __future__ import annotations


def test_plotly_is_the_cartesian_bundle_gzipped(client):
    r = client.get("/vendor/plotly.min.js", headers={"Accept-Encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-encoding"] == "gzip"
    assert int(r.headers["content-length"]) < 600_000  # 497 kB: a third of the full bundle's 1.47 MB
    assert r.content.startswith(b"/**\n* plotly.js (cartesian - minified) v4.1.1")  # httpx decoded it
    assert "max-age" in r.headers["cache-control"] and r.headers["vary"] == "Accept-Encoding"


def test_plotly_without_gzip_is_the_plain_file(client):
    r = client.get("/vendor/plotly.min.js", headers={"Accept-Encoding": "identity"})
    assert r.status_code == 200 and "content-encoding" not in r.headers
    assert len(r.content) == 1_500_041 and r.headers["content-type"].startswith("text/javascript")
