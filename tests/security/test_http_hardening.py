"""Probe findings 4, 7 and 13 against a real uvicorn: body limits before authentication, a cache that
anonymous requests cannot empty, documentation for admins only, a terse /readyz, Allow and HEAD."""

from __future__ import annotations

import socket
import time

import pytest

from carewatch.patients import repository as patients_repo


def _raw(site, request: bytes, *, chunks: list[bytes] = (), timeout_s: float = 10.0) -> bytes:
    """Send bytes on a plain socket and read the answer (httpx would not stream a lying body)."""
    host, port = site.url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=timeout_s) as sock:
        sock.sendall(request)
        answer = b""
        try:
            for chunk in chunks:
                sock.sendall(chunk)
        except OSError:  # the server answered and closed while we were still sending
            pass
        try:
            while data := sock.recv(65536):
                answer += data
        except (ConnectionResetError, TimeoutError):
            pass
        return answer


def test_oversized_login_is_refused_from_its_declared_length(site):
    t0 = time.perf_counter()
    answer = _raw(
        site,
        b"POST /api/v1/auth/login HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\n"
        b"Content-Length: 209715200\r\n\r\n",
    )  # 200 MB announced, none sent
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"application/problem+json" in answer
    assert time.perf_counter() - t0 < 20  # answered without the body: none is sent, so reading it would hang


def test_streamed_body_is_cut_off_at_the_limit(site):
    """A chunked body has no length to check first: it is refused as soon as it passes the limit."""
    head = (
        b"POST /api/v1/auth/token HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
    )
    piece = b"a" * 16384
    chunks = [b"%x\r\n%s\r\n" % (len(piece), piece)] * 64 + [b"0\r\n\r\n"]  # 1 MiB in all
    answer = _raw(site, head, chunks=chunks)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:300]


def test_ingest_reads_no_body_without_a_valid_key(site):
    answer = _raw(
        site,
        b"POST /api/v1/ingest HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Type: application/json\r\n"
        b"Content-Length: 30000000\r\nAuthorization: Bearer cwk_not-a-key\r\n\r\n",
    )
    assert answer.startswith(b"HTTP/1.1 401"), answer[:300]  # the key is checked before 30 MB are read


def test_small_json_bodies_still_work(site, password):
    r = site.http.post("/api/v1/auth/token", json={"username": "nurse", "password": password})
    assert r.status_code == 200


def test_anonymous_requests_cannot_empty_the_cache(site):
    """Only a successful, authenticated state change empties the response cache."""
    nurse = site.h["nurse"]
    assert site.http.get("/api/v1/patients", headers=nurse).status_code == 200
    with site.db.write() as s:
        patients_repo.create_patient(s, "Grace Hopper")
    for _ in range(3):
        site.http.options("/api/v1/patients")
        site.http.post("/api/v1/auth/logout")
        site.http.delete("/api/v1/alerts")
    names = [p["display_name"] for p in site.http.get("/api/v1/patients", headers=nurse).json()]
    assert "Grace Hopper" not in names  # still the cached answer (TTL 1 s by default)


@pytest.mark.parametrize("path", ["/openapi.json", "/docs", "/redoc"])
def test_api_documentation_is_for_admins(site, path):
    assert site.http.get(path).status_code == 401
    assert site.http.get(path, headers=site.h["nurse"]).status_code == 403
    r = site.http.get(path, headers=site.h["admin"])
    assert r.status_code == 200
    if path != "/openapi.json":
        assert "cdn" not in r.text.lower() and "<script>" not in r.text  # local files, no inline script
        for src in (
            "/docs/static/swagger-ui-bundle.js",
            "/docs/static/redoc.standalone.js",
            "/docs/static/swagger-init.js",
        ):
            if src in r.text:
                assert site.http.get(src).status_code == 200


@pytest.fixture
def docs_off(monkeypatch):
    monkeypatch.setenv("CAREWATCH_API_DOCS", "off")


def test_documentation_can_be_off(docs_off, site):
    assert site.http.get("/openapi.json", headers=site.h["admin"]).status_code == 404
    assert site.http.get("/docs/static/swagger-ui-bundle.js").status_code == 404


def test_readyz_tells_anonymous_callers_only_up_or_down(site):
    r = site.http.get("/readyz")
    assert r.status_code == 503 and r.json() == {"status": "unavailable"}  # no worker beats in this test
    detailed = site.http.get("/readyz", headers=site.h["admin"]).json()
    assert detailed["checks"]["database"]["ok"] and not detailed["checks"]["worker"]["ok"]
    assert "checks" not in site.http.get("/readyz", headers=site.h["rel1"]).json()


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("DELETE", "/api/v1/patients", {"GET", "HEAD", "OPTIONS", "POST"}),
        ("PUT", "/healthz", {"GET", "HEAD", "OPTIONS"}),
        ("POST", "/api/v1/alerts/1", {"GET", "HEAD", "OPTIONS"}),
    ],
)
def test_405_names_every_allowed_method(site, method, path, allow):
    r = site.http.request(method, path, headers=site.h["admin"])
    assert r.status_code == 405 and r.headers["content-type"].startswith("application/problem+json")
    assert {m.strip() for m in r.headers["allow"].split(",")} == allow


def test_head_where_get_exists(site):
    for path, headers in (("/healthz", {}), ("/api/v1/patients", site.h["nurse"])):
        get, head = site.http.get(path, headers=headers), site.http.head(path, headers=headers)
        assert head.status_code == get.status_code == 200 and head.content == b""
        assert head.headers["content-type"] == get.headers["content-type"]
    assert site.http.head("/api/v1/patients").status_code == 401  # HEAD is authenticated like GET
    options = site.http.options(f"/api/v1/patients/{site.p1}")
    assert options.status_code == 204 and "GET" in options.headers["allow"]
