"""POST /api/v1/ingest against a real uvicorn, into SQLite and PostgreSQL."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from carewatch.devices.models import Device
from carewatch.ingest import batch
from carewatch.ingest import repository as ingest_repo
from carewatch.ingest.models import FrameChunk
from carewatch.store.db import Database

AT = datetime.now(UTC).replace(microsecond=0) - timedelta(days=1)
BIN = {"content-type": batch.MEDIA_TYPE}


def walk(n, channels=6, seed=0):
    rng = np.random.default_rng(seed)
    return np.clip(512 + np.cumsum(rng.integers(-3, 4, (n, channels)), axis=0), 0, 1023).astype(np.int16)


def post(server, key, body, headers=BIN):
    return httpx.post(
        f"{server.url}/api/v1/ingest", content=body, headers={**headers, "authorization": f"Bearer {key}"}, timeout=30
    )


def stored_frames(url):
    db = Database(url)
    with db.session() as s:
        n = s.scalar(select(func.coalesce(func.sum(FrameChunk.end_seq - FrameChunk.start_seq), 0)))
    db.dispose()
    return int(n)


def test_healthz(live_server):
    assert httpx.get(f"{live_server.url}/healthz", timeout=30).json() == {"status": "ok"}


def test_binary_ingest_idempotent(live_server, registered):
    x = walk(5000)
    body = batch.encode_binary([batch.Block(0xB0A1, 1000, AT, x, link_errors=3)])
    r = post(live_server, registered["key1"], body)
    assert r.status_code == 200, r.text
    assert r.json()["stored"] == 5000 and r.json()["duplicate"] == 0
    again = post(live_server, registered["key1"], body).json()
    assert (again["stored"], again["duplicate"]) == (0, 5000)
    overlap = batch.encode_binary([batch.Block(0xB0A1, 5000, AT + timedelta(seconds=4000 / 162), walk(2000, seed=1))])
    r = post(live_server, registered["gateway_key"], overlap).json()
    assert (r["stored"], r["duplicate"]) == (1000, 1000)
    assert stored_frames(registered["url"]) == 6000
    db = Database(registered["url"])
    with db.session() as s:
        dev = s.get(Device, registered["device1"])
        assert (dev.frames_stored, dev.frames_duplicate, dev.crc_errors) == (6000, 6000, 3)
        frames = ingest_repo.load_frames(s, dev.id, AT, AT + timedelta(hours=1))
    db.dispose()
    assert np.array_equal(frames.counts[:5000], x)


def test_json_ingest_and_rejections(live_server, registered):
    doc = {
        "blocks": [
            {"radio_id": 0xB0A2, "start_seq": 0, "start_time": AT.isoformat(), "counts": walk(10, 3).tolist()},
            {"radio_id": 0xB0A2, "start_seq": 10, "start_time": AT.timestamp() + 10 / 162, "counts": [[0, 0, 2000]]},
            {"radio_id": 0xB0A1, "start_seq": 0, "start_time": AT.timestamp(), "counts": walk(4, 6).tolist()},
            {"radio_id": 0xFFFF, "start_seq": 0, "start_time": AT.timestamp(), "counts": walk(2, 6).tolist()},
            {"radio_id": 0xB0A2, "start_seq": 20, "start_time": AT.timestamp(), "counts": walk(2, 6).tolist()},
        ]
    }
    r = post(live_server, registered["key2"], json.dumps(doc), {"content-type": "application/json"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["stored"], body["duplicate"], body["rejected"]) == (10, 0, 9)
    assert body["reasons"] == {
        "counts_out_of_range": 1,
        "device_not_allowed": 4,
        "unknown_device": 2,
        "channel_count_mismatch": 2,
    }
    assert [b.get("reason") for b in body["blocks"]] == [
        None,
        "counts_out_of_range",
        "device_not_allowed",
        "unknown_device",
        "channel_count_mismatch",
    ]


@pytest.mark.parametrize(
    "body,headers,code,text",
    [
        (b"CWB1", BIN, 400, "truncated header"),
        (b"NOPE\x01\x00\x00\x00", BIN, 400, "bad magic"),
        (b"{not json", {"content-type": "application/json"}, 400, "malformed"),
        (b"hello", {"content-type": "text/plain"}, 415, "application/json"),
    ],
)
def test_bad_bodies_change_nothing(live_server, registered, body, headers, code, text):
    r = post(live_server, registered["key1"], body, headers)
    assert r.status_code == code and text in r.json()["detail"]
    assert stored_frames(registered["url"]) == 0


def test_truncated_and_oversized(live_server, registered):
    good = batch.encode_binary([batch.Block(0xB0A1, 0, AT, walk(100)), batch.Block(0xB0A1, 100, AT, walk(100))])
    r = post(live_server, registered["key1"], good[:-1])
    assert r.status_code == 400 and "truncated" in r.json()["detail"]
    big = batch.encode_binary([batch.Block(0xB0A1, 0, AT, np.zeros((3_000_000, 6), np.int16))])
    r = post(live_server, registered["key1"], big)
    assert r.status_code == 413
    assert stored_frames(registered["url"]) == 0


def test_auth_required(live_server, registered):
    body = batch.encode_binary([batch.Block(0xB0A1, 0, AT, walk(10))])
    assert httpx.post(f"{live_server.url}/api/v1/ingest", content=body, headers=BIN, timeout=30).status_code == 401
    assert post(live_server, "cw_nope_nope", body).status_code == 401
    assert stored_frames(registered["url"]) == 0


def test_service_migrates_on_start(tmp_path, monkeypatch):
    from carewatch.store import migrate
    from tests.support.fixtures import LiveServer

    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.setenv("CAREWATCH_DATA_DIR", str(tmp_path / "fresh"))
    server = LiveServer().start()
    try:
        assert httpx.get(f"{server.url}/healthz", timeout=30).status_code == 200
    finally:
        server.stop()
    assert migrate.is_current(f"sqlite:///{tmp_path / 'fresh' / 'carewatch.sqlite'}")
