"""``carewatch user create``, ``carewatch serve`` (a real uvicorn process) and the API benchmark."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import httpx
import pytest

from carewatch.bench.api import run_api_bench
from carewatch.bench.net import free_port
from tests.support.api import wait_until_serving

PASSWORD = "a long enough passphrase"


def _run(args, env, stdin=None):
    return subprocess.run(
        [sys.executable, "-m", "carewatch", *args],
        input=stdin,
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )


@pytest.fixture
def env(env_database, tmp_path):
    if not env_database.startswith("sqlite"):
        pytest.skip("subprocess start-up dominates; the database side is covered by the other API tests")
    return {
        "DATABASE_URL": env_database,
        "CAREWATCH_DATA_DIR": str(tmp_path / "data"),
        "CAREWATCH_SECRET_KEY": "test-pepper",
    }


@pytest.mark.slow
def test_user_create_and_serve(env, env_database):
    r = _run(["user", "create", "--role", "admin", "--username", "root", "--password-stdin"], env, PASSWORD + "\n")
    assert r.returncode == 0, r.stderr
    assert "created admin root" in r.stdout
    r = _run(["user", "create", "--role", "admin", "--username", "root", "--password-stdin"], env, PASSWORD + "\n")
    assert r.returncode == 2 and "username taken" in r.stderr and "Traceback" not in r.stderr
    r = _run(["user", "create", "--role", "relative", "--username", "gen"], env, "")  # no tty: generated
    assert r.returncode == 0 and "password: " in r.stdout
    generated = r.stdout.split("password: ")[1].strip()

    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "carewatch", "serve", "--port", str(port), "--workers", "2", "--log-level", "warning"],
        env={**os.environ, **env, "CAREWATCH_TRUSTED_PROXIES": "127.0.0.1"},
    )  # a local proxy
    try:
        base = f"http://127.0.0.1:{port}"
        wait_until_serving(base, proc)
        page = httpx.get(f"{base}/")
        assert "server" not in page.headers  # no banner
        assert "script-src 'self'" in page.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in page.headers["content-security-policy"]
        assert page.headers["x-content-type-options"] == "nosniff"
        assert page.headers["referrer-policy"] == "no-referrer"
        assert "strict-transport-security" not in page.headers  # plain HTTP here
        https = httpx.get(f"{base}/healthz", headers={"X-Forwarded-Proto": "https"})  # through a local proxy
        assert https.headers["strict-transport-security"].startswith("max-age=")
        tok = httpx.post(f"{base}/api/v1/auth/token", json={"username": "root", "password": PASSWORD}).json()
        assert (
            httpx.get(f"{base}/api/v1/auth/me", headers={"Authorization": f"Bearer {tok['access_token']}"}).json()[
                "role"
            ]
            == "admin"
        )
        assert (
            httpx.post(f"{base}/api/v1/auth/token", json={"username": "gen", "password": generated}).status_code == 200
        )
        assert httpx.get(f"{base}/docs").status_code == 401  # the schema is for admins (CAREWATCH_API_DOCS)
        docs = httpx.get(f"{base}/docs", headers={"Authorization": f"Bearer {tok['access_token']}"})
        assert (
            docs.status_code == 200 and "/docs/static/swagger-ui-bundle.js" in docs.text and "<script>" not in docs.text
        )
        assert httpx.get(f"{base}/docs/static/swagger-ui-bundle.js").status_code == 200  # served here, not by a CDN
        assert httpx.get(f"{base}/api/v1/patients").headers["content-type"] == "application/problem+json"
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(20)


@pytest.mark.slow
def test_bench_api_small(env_database):
    if not env_database.startswith("sqlite"):
        pytest.skip("the benchmark makes its own SQLite database")
    out = run_api_bench(patients=3, days=1, clients=5, seconds=1.0, workers=1, warmup_s=0.3, cache_ttl_s=(0.0,))
    for run in ("uncached",):
        for name in ("patient_list", "speed_24h"):
            r = out[run][name]
            assert r["requests"] > 0 and r["errors"] == 0 and r["p99_ms"] >= r["p50_ms"] > 0
