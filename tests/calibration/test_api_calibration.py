"""Admin calibration over HTTP: the guided six-position procedure from uploads and from the board's frames,
still offsets, stillness indicator, history, activate/roll back with re-queue; nurses are refused."""

from __future__ import annotations

import io
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select

from carewatch.calibration import service as calibration_service
from carewatch.devices.models import Device
from carewatch.ingest import repository as ingest_repo
from carewatch.signal.calibrate import ORIENTATIONS
from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.sim.board import BoardErrors
from carewatch.windows.models import AnalysisWindow
from tests.support.api import assert_problem, ingest_counts
from tests.support.fixtures import FakeClock

V = "/api/v1"
FS = 162.0


def _axis(o):
    v = np.zeros(3)
    v["xyz".index(o[1])] = 1.0 if o[0] == "+" else -1.0
    return v


def _at_rest(board, o, rng, seconds=4.0, shake=False):
    up = _axis(o)
    other = np.roll(up, 1)
    up = np.cos(0.01) * up + np.sin(0.01) * other
    force = np.tile(STANDARD_GRAVITY_MPS2 * up, (int(seconds * FS), 2, 1))
    if shake:
        force[:, :, 1] += 3 * np.sin(np.linspace(0, 30, len(force)))[:, None]
    return board.to_counts(force, rng)


def _csv(counts):
    buf = io.StringIO()
    buf.write("t,a1x,a1y,a1z,a2x,a2y,a2z\n")
    flat = counts.reshape(len(counts), -1)
    for i, row in enumerate(flat):
        buf.write(f"{i / FS:.6f}," + ",".join(str(int(v)) for v in row) + "\n")
    return buf.getvalue().encode()


@pytest.fixture(autouse=True)
def clock(monkeypatch, world) -> FakeClock:
    """The calibration service's clock, still from the end of the seed on: "the newest frame is at most 5 s old"
    must not depend on how long the machine takes between storing frames and asking for them."""
    fake = FakeClock()
    monkeypatch.setattr(calibration_service, "utcnow", fake)
    return fake


@pytest.fixture
def board():
    return BoardErrors.draw(2, np.random.default_rng(5))


@pytest.fixture
def device_id(world, db):
    with db.session() as s:
        return s.scalar(select(Device.id).where(Device.serial_number == f"BENCH-{world['p1']}"))


def test_six_position_procedure_from_uploads(client, world, board, device_id):
    a = world["h"]["admin"]
    rng = np.random.default_rng(1)
    r = client.post(f"{V}/devices/{device_id}/calibration-sessions", headers=a)
    assert r.status_code == 201
    sess = r.json()
    assert sess["next"] == "+x" and "x axis pointing up" in sess["instruction"]
    base = f"{V}/devices/{device_id}/calibration-sessions/{sess['id']}"
    for o in ORIENTATIONS:
        counts = _at_rest(board, o, rng, shake=(o == "-y"))
        r = client.post(f"{base}/captures/{o}/upload", headers=a, files={"file": (f"{o}.csv", _csv(counts))})
        assert r.status_code == 200, r.text
    sess = r.json()
    assert sess["captures"]["-y"]["still"] is False and "moved" in sess["captures"]["-y"]["reason"]
    assert sess["remaining"] == ["-y"] and sess["next"] == "-y"
    assert "-y" in assert_problem(client.post(f"{base}/fit", headers=a, json={}), 409)["detail"]
    r = client.post(
        f"{base}/captures/-y/upload", headers=a, files={"file": ("y.csv", _csv(_at_rest(board, "-y", rng)))}
    )
    assert r.json()["remaining"] == [] and r.json()["next"] is None
    r = client.post(f"{base}/fit", headers=a, json={"note": "ward round", "requeue": False})
    assert r.status_code == 201, r.text
    cal = r.json()["calibration"]
    assert cal["version"] == 1 and cal["quality"]["method"] == "six_position"
    np.testing.assert_allclose(cal["document"]["zero_counts"], board.zero_counts, atol=0.6)
    np.testing.assert_allclose(cal["document"]["counts_per_mps2"], board.counts_per_mps2, rtol=0.004)
    assert cal["quality"]["max_residual_mps2"] < 0.05
    assert set(cal["quality"]["residuals"]) == set(ORIENTATIONS)
    done = client.get(base, headers=a).json()
    assert done["status"] == "fitted" and done["calibration_id"] == cal["id"]
    assert_problem(client.post(f"{base}/fit", headers=a, json={}), 409)
    assert_problem(client.post(f"{base}/captures/+x/upload", headers=a, files={"file": ("a.csv", b"t,ax\n")}), 409)


def test_upload_validation(client, world, device_id):
    a = world["h"]["admin"]
    sess = client.post(f"{V}/devices/{device_id}/calibration-sessions", headers=a).json()
    base = f"{V}/devices/{device_id}/calibration-sessions/{sess['id']}"
    body = assert_problem(
        client.post(f"{base}/captures/+x/upload", headers=a, files={"file": ("junk.csv", b"hello,world\n1,2\n")}), 422
    )
    assert "junk.csv" in body["detail"] or body["errors"][0]["loc"] == ["file"]
    one = "t,ax,ay,az\n" + "".join(f"{i / FS},512,512,600\n" for i in range(700))
    body = assert_problem(client.post(f"{base}/captures/+x/upload", headers=a, files={"file": ("one.csv", one)}), 422)
    assert "sensors" in body["detail"]
    assert_problem(client.post(f"{base}/captures/+w/upload", headers=a, files={"file": ("x.csv", one)}), 422)
    assert client.post(f"{base}/discard", headers=a).json()["status"] == "discarded"
    assert_problem(client.get(f"{V}/devices/{device_id}/calibration-sessions/999", headers=a), 404)


def test_still_offsets_and_capture_from_recent_frames(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    t0 = clock.now - timedelta(seconds=10 - 1 / FS)  # the newest frame now: a live board
    ingest_counts(db, device_id, _at_rest(board, "+z", np.random.default_rng(2), seconds=10), t0)
    st = client.get(f"{V}/devices/{device_id}/stillness", headers=a).json()
    assert st["still"] is True and abs(st["gravity_mps2"][2] - 9.8) < 2.0
    sess = client.post(f"{V}/devices/{device_id}/calibration-sessions", headers=a).json()
    r = client.post(
        f"{V}/devices/{device_id}/calibration-sessions/{sess['id']}/captures/+z", headers=a, json={"seconds": 5}
    )
    cap = r.json()["captures"]["+z"]
    assert cap["still"] and cap["source"]["source"] == "frames" and cap["source"]["frames"] == 810
    r = client.post(f"{V}/devices/{device_id}/calibrations/still", headers=a, json={"up": "+z", "seconds": 5})
    assert r.status_code == 201, r.text
    cal = r.json()["calibration"]
    assert cal["quality"]["method"] == "still" and cal["quality"]["capture"]["still"]
    zero = np.array(cal["document"]["zero_counts"])
    np.testing.assert_allclose(zero[[0, 1, 3, 4]], board.zero_counts[[0, 1, 3, 4]], atol=3.5)  # x, y: tilt 0.01
    old = (t0 - timedelta(days=5)).isoformat()
    assert_problem(
        client.post(f"{V}/devices/{device_id}/calibrations/still", headers=a, json={"up": "+z", "end_at": old}), 422
    )


def test_history_activate_rollback_and_requeue(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    rng = np.random.default_rng(3)
    t0 = clock.now - timedelta(seconds=8 - 1 / FS)
    ingest_counts(db, device_id, _at_rest(board, "+z", rng, seconds=8), t0)
    v1 = client.post(f"{V}/devices/{device_id}/calibrations/still", headers=a, json={"up": "+z"}).json()
    v2 = client.post(f"{V}/devices/{device_id}/calibrations/still", headers=a, json={"up": "+z"}).json()
    assert (v1["calibration"]["version"], v2["calibration"]["version"]) == (1, 2)
    since = clock.now - timedelta(hours=2)
    r = client.post(
        f"{V}/devices/{device_id}/calibrations/1/activate",
        headers=a,
        json={"effective_from": since.isoformat(), "requeue": True},
    )
    assert r.status_code == 201
    v3 = r.json()
    assert v3["calibration"]["version"] == 3 and v3["calibration"]["document"] == v1["calibration"]["document"]
    assert v3["calibration"]["quality"]["activated_from_version"] == 1
    with db.session() as s:
        pending = s.scalars(
            select(AnalysisWindow).where(AnalysisWindow.device_id == device_id, AnalysisWindow.status == "pending")
        ).all()
    assert v3["requeued_windows"] == len(pending) >= 11
    assert all(w.end_at > since for w in pending)
    hist = client.get(f"{V}/devices/{device_id}/calibrations", headers=a).json()
    assert [h["version"] for h in hist] == [1, 2, 3]
    assert_problem(client.post(f"{V}/devices/{device_id}/calibrations/9/activate", headers=a, json={}), 404)


def test_every_version_keeps_the_boards_mount(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    rng = np.random.default_rng(4)
    ingest_counts(db, device_id, _at_rest(board, "+z", rng, seconds=8), clock.now - timedelta(seconds=8 - 1 / FS))
    url = f"{V}/devices/{device_id}/calibrations"
    first = client.post(f"{url}/still", headers=a, json={"up": "+z"}).json()["calibration"]
    assert first["document"]["mount"] == "foot"  # a slipper board unless the admin says otherwise
    body = client.post(f"{url}/still", headers=a, json={"up": "+z", "mount": "body"}).json()["calibration"]
    again = client.post(f"{url}/still", headers=a, json={"up": "+z"}).json()["calibration"]
    assert (body["document"]["mount"], again["document"]["mount"]) == ("body", "body")
    back = client.post(f"{url}/{first['version']}/activate", headers=a, json={}).json()["calibration"]
    assert back["document"]["mount"] == "foot" and back["quality"]["mount_changed_from"] == "body"
    problem = assert_problem(client.post(f"{url}/still", headers=a, json={"up": "+z", "mount": "hat"}), 422)
    assert "mount" in str(problem)


def test_separation_endpoint_checks(client, world, db, device_id, clock):
    a = world["h"]["admin"]
    now = clock.now
    body = {"start_at": (now - timedelta(minutes=5)).isoformat(), "end_at": now.isoformat()}
    assert (
        "frames"
        in assert_problem(client.post(f"{V}/devices/{device_id}/calibrations/separation", headers=a, json=body), 422)[
            "detail"
        ]
    )
    assert_problem(
        client.post(
            f"{V}/devices/{device_id}/calibrations/separation", headers=a, json={**body, "end_at": body["start_at"]}
        ),
        422,
    )


def test_only_admins_calibrate(client, world, device_id):
    for who in ("nurse", "rel1"):
        h = world["h"][who]
        assert_problem(client.post(f"{V}/devices/{device_id}/calibration-sessions", headers=h), 403)
        assert_problem(client.get(f"{V}/devices/{device_id}/calibrations", headers=h), 403)
        assert_problem(client.post(f"{V}/devices/{device_id}/calibrations/still", headers=h, json={}), 403)
        assert_problem(client.post(f"{V}/devices/{device_id}/calibrations/1/activate", headers=h, json={}), 403)
        assert_problem(client.get(f"{V}/devices/{device_id}/stillness", headers=h), 403)


# --- a live board behind a lossy radio link (the demo loses 2 % of frames and corrupts 0.5 %) ----------------


def _stream(db, device_id, segments, *, now, ago_s=0.0, start_seq=0, seed=0):
    """Store what arrives of consecutive stretches of a board's frames, the newest ``ago_s`` before now.

    ``segments``: ``(counts, loss, holes)`` each — a fraction of frames lost at random and spans
    ``(from_s, to_s)`` (from the stretch's start) lost entirely.  Stored as runs of consecutive
    frames, like the gateway does.  Returns the start time of every stretch.
    """
    counts = np.concatenate([c.reshape(len(c), -1) for c, _, _ in segments])
    keep, starts, k = np.ones(len(counts), bool), [], 0
    rng = np.random.default_rng(seed)
    t0 = now - timedelta(seconds=ago_s + (len(counts) - 1) / FS)
    for c, loss, holes in segments:
        keep[k : k + len(c)] = rng.random(len(c)) >= loss
        for a, b in holes:
            keep[k + int(a * FS) : k + int(b * FS)] = False
        starts.append(t0 + timedelta(seconds=k / FS))
        k += len(c)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
    runs = [
        ingest_repo.FrameRun(start_seq + int(i), t0 + timedelta(seconds=int(i) / FS), counts[i:j])
        for i, j in zip(edges[::2], edges[1::2])
    ]
    with db.write() as s:
        ingest_repo.ingest_runs(s, {device_id: runs})
    return starts


DEMO_LOSS = 0.025  # 2 % lost + 0.5 % corrupted (dropped by the CRC check)


def test_stillness_and_captures_use_the_frames_that_arrived(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    dev = f"{V}/devices/{device_id}"
    rng = np.random.default_rng(7)
    # the six positions one after the other, 4 s each, the last one ending now
    starts = _stream(db, device_id, [(_at_rest(board, o, rng), DEMO_LOSS, ()) for o in ORIENTATIONS], now=clock.now)
    r = client.get(f"{dev}/stillness", headers=a)
    assert r.status_code == 200, r.text
    st = r.json()
    assert st["still"] is True and st["reason"] == "", st
    assert 0.9 < st["coverage"] < 1.0 and st["longest_gap_s"] < 0.1
    sess = client.post(f"{dev}/calibration-sessions", headers=a).json()
    for o, start in zip(ORIENTATIONS, starts):
        end = start + timedelta(seconds=3.9)
        r = client.post(
            f"{dev}/calibration-sessions/{sess['id']}/captures/{o}",
            headers=a,
            json={"seconds": 3, "end_at": end.isoformat()},
        )
        assert r.status_code == 200, r.text
        cap = r.json()["captures"][o]
        assert cap["still"], cap
        assert cap["duration_s"] == pytest.approx(3.0, abs=0.01) and 0.9 < cap["coverage"] < 1.0
        assert 0.9 * 3 * FS < cap["source"]["frames"] < 3 * FS
    r = client.post(f"{dev}/calibration-sessions/{sess['id']}/fit", headers=a, json={})
    assert r.status_code == 201, r.text
    doc = r.json()["calibration"]["document"]
    np.testing.assert_allclose(doc["zero_counts"], board.zero_counts, atol=0.8)
    np.testing.assert_allclose(doc["counts_per_mps2"], board.counts_per_mps2, rtol=0.005)
    # the board is assigned to a patient and was turned over seconds ago: a quick offset waits for 30 s of rest
    r = client.post(f"{dev}/calibrations/still", headers=a, json={"up": "-z", "seconds": 3})
    assert "wait 30 s" in _refusal(r, "worn")["detail"]


def _refusal(r, code):
    body = assert_problem(r, 422)
    assert body["type"].endswith("/capture-refused") and body["refusal"] == code, body
    return body


def test_refusals_name_the_real_reason(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    dev = f"{V}/devices/{device_id}"
    sess = client.post(f"{dev}/calibration-sessions", headers=a).json()
    capture = f"{dev}/calibration-sessions/{sess['id']}/captures/+z"
    # a board that never sent anything: the only case that is really "no frames from the board"
    with db.write() as s:
        s.get(Device, device_id).last_frame_at = None
    assert "no frames yet" in _refusal(client.get(f"{dev}/stillness", headers=a), "no_frames")["detail"]
    _refusal(client.post(capture, headers=a, json={"seconds": 3}), "no_frames")
    rng = np.random.default_rng(8)
    still = lambda: _at_rest(board, "+z", rng, seconds=6)
    # good reception, then a 1.2 s radio gap, then poor reception; silent for the last 12 s
    good, gappy, poor = _stream(
        db,
        device_id,
        [(still(), DEMO_LOSS, ()), (still(), DEMO_LOSS, [(2.0, 3.2)]), (still(), 0.6, ())],
        now=clock.now,
        ago_s=12,
    )
    body = _refusal(client.get(f"{dev}/stillness", headers=a), "stale")
    assert "no frames for 12 s" in body["detail"] and body["silent_s"] == pytest.approx(12, abs=1.5)
    _refusal(client.post(capture, headers=a, json={"seconds": 3}), "stale")

    # … earlier spans can still be captured by naming their end, under the same coverage rule
    def at(start, s):
        return {"seconds": 3, "end_at": (start + timedelta(seconds=s)).isoformat()}

    body = _refusal(client.post(capture, headers=a, json=at(poor, 5.9)), "low_coverage")
    assert "of the samples of the last 3 s arrived" in body["detail"] and "80 %" in body["detail"]
    assert 0.3 < body["coverage"] < 0.5
    body = _refusal(client.post(capture, headers=a, json=at(gappy, 4.0)), "long_gap")
    assert "no samples for 1.2 s" in body["detail"] and body["longest_gap_s"] == pytest.approx(1.2, abs=0.02)
    assert client.get(f"{dev}/calibration-sessions/{sess['id']}", headers=a).json()["captures"] == {}
    r = client.post(capture, headers=a, json=at(good, 5.9))
    assert r.status_code == 200 and r.json()["captures"]["+z"]["still"], r.text
    # a board that moves: the indicator says so, the quick offsets are refused with the spread
    _stream(
        db,
        device_id,
        [(_at_rest(board, "+z", rng, seconds=6, shake=True), DEMO_LOSS, ())],
        now=clock.now,
        start_seq=10_000,
    )
    st = client.get(f"{dev}/stillness", headers=a).json()
    assert st["still"] is False and "moved: spread" in st["reason"], st
    body = _refusal(client.post(f"{dev}/calibrations/still", headers=a, json={"up": "+z", "seconds": 3}), "moved")
    assert "moved: spread" in body["detail"] and body["max_spread_mps2"] > 0.1
    # a board switched on 0.8 s ago (after 6 s off): too little of the span yet
    _stream(db, device_id, [(still()[:130], 0.0, ())], now=clock.now, start_seq=20_000)
    body = _refusal(client.get(f"{dev}/stillness", headers=a), "long_gap")
    assert "no samples for 1.2 s of the last 2 s" in body["detail"]


# --- the capture must show the axis it claims; a worn or tilted board is refused (issue 23, item 5) ---------


def _tilted(board, o, rng, deg, seconds=4.0):
    up = _axis(o)
    other = np.roll(up, 1)
    t = np.radians(deg)
    force = np.tile(STANDARD_GRAVITY_MPS2 * (np.cos(t) * up + np.sin(t) * other), (int(seconds * FS), 2, 1))
    return board.to_counts(force, rng)


def test_a_capture_must_show_the_axis_it_claims(client, world, board, device_id):
    a = world["h"]["admin"]
    rng = np.random.default_rng(11)
    sess = client.post(f"{V}/devices/{device_id}/calibration-sessions", headers=a).json()
    base = f"{V}/devices/{device_id}/calibration-sessions/{sess['id']}"
    flat = _csv(_at_rest(board, "+z", rng))  # lying flat, z up, but labelled +x
    body = _refusal(client.post(f"{base}/captures/+x/upload", headers=a, files={"file": ("x.csv", flat)}), "wrong_axis")
    assert body["field"] == "orientation" and body["shows"] == "+z"
    assert "this capture has z up, not +x: turn the board so that its x axis points up" in body["detail"]
    upside_down = _csv(_at_rest(board, "+x", rng))
    body = _refusal(
        client.post(f"{base}/captures/-x/upload", headers=a, files={"file": ("x.csv", upside_down)}), "wrong_axis"
    )
    assert "has x up, not -x: turn the board so that its x axis points down" in body["detail"]
    assert client.get(base, headers=a).json()["captures"] == {}  # nothing recorded
    r = client.post(
        f"{base}/captures/+x/upload", headers=a, files={"file": ("x.csv", _csv(_at_rest(board, "+x", rng)))}
    )
    assert r.status_code == 200 and r.json()["captures"]["+x"]["still"], r.text
    # the quick offset is checked the same way
    body = _refusal(
        client.post(
            f"{V}/devices/{device_id}/calibrations/still/upload",
            headers=a,
            data={"up": "+x"},
            files={"file": ("z.csv", flat)},
        ),
        "wrong_axis",
    )
    assert body["field"] == "up"


def test_quick_offsets_refuse_a_worn_tilted_board(client, world, db, board, device_id, clock):
    a = world["h"]["admin"]
    rng = np.random.default_rng(12)
    url = f"{V}/devices/{device_id}/calibrations"
    # the patient walked until 5 s ago, then sat still with the board tilted 5°
    walk = _at_rest(board, "+z", rng, seconds=20, shake=True)
    sit = _tilted(board, "+z", rng, 5.0, seconds=5)
    _stream(db, device_id, [(walk, 0.0, ()), (sit, 0.0, ())], now=clock.now)
    body = _refusal(client.post(f"{url}/still", headers=a, json={"up": "+z", "seconds": 4}), "tilted")
    assert "tilted 5° from z up" in body["detail"] and body["field"] == "up"
    # level, but the board is assigned to the patient and moved in the 30 s before: being worn
    clock.advance(5)
    _stream(db, device_id, [(_at_rest(board, "+z", rng, seconds=5), 0.0, ())], now=clock.now, start_seq=10_000)
    body = _refusal(client.post(f"{url}/still", headers=a, json={"up": "+z", "seconds": 4}), "worn")
    assert "assigned to a patient and moved" in body["detail"] and "take it off the patient" in body["detail"]
    assert client.get(url, headers=a).json() == []  # no version stored
    # off the patient and at rest on a table for 40 s: accepted
    clock.advance(40)
    _stream(db, device_id, [(_at_rest(board, "+z", rng, seconds=40), 0.0, ())], now=clock.now, start_seq=20_000)
    r = client.post(f"{url}/still", headers=a, json={"up": "+z", "seconds": 4})
    assert r.status_code == 201, r.text
