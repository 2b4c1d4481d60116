"""The dashboard's JS and CSS over a real HTTP connection (uvicorn): gzipped when the browser accepts it,
with an ETag per representation and ``Cache-Control: no-cache``, so a reload costs a 304 without a body."""

from __future__ import annotations

import gzip
from importlib.resources import files
from pathlib import Path

import httpx
import pytest

FRONTEND = Path(str(files("carewatch") / "frontend"))


@pytest.fixture
def http(live_server):
    # httpx would decode gzip by itself: read the raw bytes to see what went over the wire
    with httpx.Client(base_url=live_server.url, timeout=30) as c:
        yield c


def raw_get(c: httpx.Client, path: str, **headers: str) -> tuple[httpx.Response, bytes]:
    with c.stream("GET", path, headers=headers) as r:
        return r, b"".join(r.iter_raw())


@pytest.mark.parametrize("path", ["/js/app.js", "/js/views/patient.js", "/css/app.css", "/"])
def test_text_files_go_out_gzipped_with_a_revalidated_etag(http, path):
    r, wire = raw_get(http, path, **{"Accept-Encoding": "gzip, deflate, br"})
    assert r.status_code == 200
    assert r.headers["content-encoding"] == "gzip" and r.headers["vary"] == "Accept-Encoding"
    assert r.headers["cache-control"] == "no-cache" and r.headers["etag"].endswith('-gzip"')
    source = (FRONTEND / (path.lstrip("/") or "index.html")).read_bytes()
    assert gzip.decompress(wire) == source
    assert int(r.headers["content-length"]) == len(wire) < len(source) / 2
    # the browser's next load revalidates: 304, no body, the same tag
    again, body = raw_get(http, path, **{"Accept-Encoding": "gzip", "If-None-Match": r.headers["etag"]})
    assert again.status_code == 304 and body == b"" and again.headers["etag"] == r.headers["etag"]


def test_without_gzip_the_plain_file_has_its_own_etag(http):
    r, wire = raw_get(http, "/js/app.js", **{"Accept-Encoding": "identity"})
    assert r.status_code == 200 and "content-encoding" not in r.headers
    assert wire == (FRONTEND / "js" / "app.js").read_bytes()
    assert r.headers["cache-control"] == "no-cache" and r.headers["vary"] == "Accept-Encoding"
    zipped, _ = raw_get(http, "/js/app.js", **{"Accept-Encoding": "gzip"})
    assert r.headers["etag"] != zipped.headers["etag"]  # two representations, two tags
    # a gzip tag does not validate the plain file
    other, body = raw_get(
        http, "/js/app.js", **{"Accept-Encoding": "gzip;q=0", "If-None-Match": zipped.headers["etag"]}
    )
    assert other.status_code == 200 and body == wire
    same, body = raw_get(http, "/js/app.js", **{"Accept-Encoding": "identity", "If-None-Match": r.headers["etag"]})
    assert same.status_code == 304 and body == b""


def test_the_whole_dashboard_transfers_compressed(http):
    """Every JS module and style sheet of the dashboard, as a cold browser loads them: 35 % of their size."""
    paths = sorted("/" + str(p.relative_to(FRONTEND)) for p in FRONTEND.rglob("*") if p.suffix in {".js", ".css"})
    plain = wire = 0
    for path in paths:
        r, body = raw_get(http, path, **{"Accept-Encoding": "gzip"})
        assert r.status_code == 200 and r.headers["content-encoding"] == "gzip", path
        plain += (FRONTEND / path.lstrip("/")).stat().st_size
        wire += len(body)
    print(f"\n{len(paths)} JS and CSS files: {plain / 1000:.0f} kB, {wire / 1000:.0f} kB gzipped")
    assert wire < plain * 0.4  # 186 kB -> 65 kB when measured
