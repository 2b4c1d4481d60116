"""The IMU slipper board on the radio link: its frame (kind 3, six int16 channels), beside the paper's boards,
through a real pty and gateway into the store bit-exact, and the kind checked at ingest."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest
from sqlalchemy import select

from carewatch.devices.models import Device
from carewatch.ingest import batch
from carewatch.ingest import repository as ingest_repo
from carewatch.ingest.radio import FRAME_BYTES, RadioParser, encode_frames
from carewatch.ingest.simdevice import PtyLink, frame_bytes
from carewatch.ingest.sinks import DatabaseSink
from carewatch.signal.boards import IMU, PAIR, BoardKind
from carewatch.sim import simulate
from carewatch.store.db import Database
from tests.support.gateway import ThreadedGateway, wait_for

IMU_RADIO = 0xB0A3
FAR = (datetime(2000, 1, 1, tzinfo=UTC), datetime(2100, 1, 1, tzinfo=UTC))


def imu_counts(n: int, seed: int = 0) -> np.ndarray:
    """The whole int16 range, rails included."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(-32768, 32768, (n, 6)).astype(np.int16)
    counts[0], counts[1] = -32768, 32767
    return counts


def test_imu_frame_layout_and_round_trip():
    counts = imu_counts(500)
    data = encode_frames(IMU_RADIO, 7, np.arange(500) + 65300, counts, kind=BoardKind.IMU)
    assert FRAME_BYTES[IMU.radio_code] == 24 and len(data) == 500 * 24
    first = data[:24]
    assert first[:2] == b"\xa5\x5a" and first[7] == 3, "byte 7 is the board kind"
    assert np.frombuffer(first[10:22], "<i2").tolist() == counts[0].tolist()
    frames = RadioParser().feed(data, 1.0, final=True)
    assert len(frames) == 500 and np.array_equal(frames.counts, counts)
    assert set(frames.kind_code.tolist()) == {3} and frames.seq16[0] == 65300 and frames.boot[0] == 7
    with pytest.raises(ValueError, match="6 channels"):
        encode_frames(IMU_RADIO, 0, np.arange(3), counts[:3, :3], kind=BoardKind.IMU)


def test_mixed_kinds_on_one_link_with_corruption_and_byte_splits():
    """Pair, single and IMU frames interleaved, some corrupted, fed in odd read sizes: every intact frame once."""
    rng = np.random.default_rng(3)
    pair = np.clip(512 + rng.integers(-200, 200, (300, 6)), 0, 1023).astype(np.int16)
    single = pair[:, :3]
    imu = imu_counts(300, seed=4)
    streams = [
        np.frombuffer(encode_frames(1, 0, np.arange(300), pair), np.uint8).reshape(300, -1),
        np.frombuffer(encode_frames(2, 0, np.arange(300), single), np.uint8).reshape(300, -1),
        np.frombuffer(encode_frames(3, 0, np.arange(300), imu, kind=BoardKind.IMU), np.uint8).reshape(300, -1).copy(),
    ]
    bad = rng.random(300) < 0.05
    streams[2][bad, 12] ^= 0x10  # a bit flipped in the IMU payload: its CRC fails
    data = b"".join(s[i].tobytes() for i in range(300) for s in streams)
    parser, got = RadioParser(), []
    pos = 0
    while pos < len(data):
        step = int(rng.integers(1, 60))
        got.append(parser.feed(data[pos : pos + step], pos / 1000.0))
        pos += step
    got.append(parser.feed(b"", 99.0, final=True))
    rid = np.concatenate([g.radio_id for g in got])
    counts = np.concatenate([g.counts for g in got])
    assert np.array_equal(counts[rid == 1], pair)
    assert np.array_equal(counts[rid == 2][:, :3], single)
    assert np.array_equal(counts[rid == 3], imu[~bad])
    assert parser.stats.crc_errors == int(bad.sum())


def test_binary_and_json_batches_carry_the_kind():
    at = datetime(2026, 12, 1, tzinfo=UTC)
    blocks = [
        batch.Block(IMU_RADIO, 10, at, imu_counts(5), 0, BoardKind.IMU),
        batch.Block(1, 10, at, np.full((3, 6), 512, np.int16)),
    ]
    back = batch.decode_binary(batch.encode_binary(blocks), max_frames=100)
    assert [b.kind for b in back] == [BoardKind.IMU, None]
    assert np.array_equal(back[0].counts, blocks[0].counts)
    body = (
        b'{"blocks": [{"radio_id": 5, "start_seq": 0, "start_time": 1.8e9, "counts": [[1,2,3,4,5,6]], "kind": "imu"}]}'
    )
    assert batch.decode_json(body, max_frames=10)[0].kind == BoardKind.IMU
    with pytest.raises(batch.MalformedBatch, match="kind"):
        batch.decode_json(body.replace(b'"imu"', b'"triple"'), max_frames=10)
    raw = bytearray(batch.encode_binary(blocks[:1]))
    raw[8 + 5] = 9  # the block's board-kind byte
    with pytest.raises(batch.MalformedBatch, match="board kind 9"):
        batch.decode_binary(bytes(raw), max_frames=100)


def test_simulated_imu_board_through_a_pty_and_the_gateway_bit_exact(registered, tmp_path):
    """A foot-worn IMU board's real counts with 2 % loss and 1 % corruption: every intact frame stored once,
    bit-exact, at the board's own 104 Hz, and the stored kind is the board's."""
    sim = simulate("pacing", seed=2, duration_s=40.0, mount="foot", board="imu")
    counts = sim.board_counts()
    data, result = frame_bytes(counts, radio_id=IMU_RADIO, seed=5, loss_rate=0.02, corrupt_rate=0.01, kind=sim.board)
    link = PtyLink(tmp_path / "tty")
    try:
        with ThreadedGateway(link.link, tmp_path / "spool", DatabaseSink(registered["url"])) as gw:
            wait_for(gw.connected.is_set, what="gateway connected")
            link.write(data)
            wait_for(lambda: gw.stats.stored >= len(result.intact), what="all intact frames stored")
    finally:
        link.close()
    db = Database(registered["url"])
    with db.session() as s:
        device = s.scalar(select(Device).where(Device.radio_id == IMU_RADIO))
        frames = ingest_repo.load_frames(s, device.id, *FAR)
    db.dispose()
    assert device.kind == "imu" and device.frames_rejected == 0
    idx = frames.seq - frames.seq[0] + result.intact[0]
    assert np.array_equal(idx, result.intact) and np.array_equal(frames.counts, counts[result.intact])
    steps = np.diff(frames.t)[np.diff(frames.seq) == 1]
    assert np.allclose(steps, 1 / IMU.sampling_hz, atol=1e-4)


def test_frames_of_another_kind_are_refused(registered, tmp_path):
    """IMU frames sent under a pair board's radio id are not stored as a pair's six channels."""
    data, _ = frame_bytes(imu_counts(300), radio_id=0xB0A1, seed=1, kind=BoardKind.IMU)
    link = PtyLink(tmp_path / "tty")
    try:
        with ThreadedGateway(link.link, tmp_path / "spool", DatabaseSink(registered["url"])) as gw:
            wait_for(gw.connected.is_set, what="gateway connected")
            link.write(data)
            wait_for(lambda: gw.stats.frames >= 300, what="frames read")
            wait_for(lambda: gw.stats.rejected >= 300, what="frames refused")
    finally:
        link.close()
    db = Database(registered["url"])
    with db.session() as s:
        pair = s.scalar(select(Device).where(Device.radio_id == 0xB0A1))
        assert pair.kind == PAIR.kind and pair.frames_stored == 0 and pair.frames_rejected == 300
    db.dispose()


def test_a_simulated_board_keeps_its_sample_clock_through_radio_losses(monkeypatch):
    """Frames the radio lost still took their sample periods: the frames after them leave the board later.

    On a fake clock (no real sleeping): each write goes out at the sample instant of its first frame."""
    from carewatch.ingest import simdevice

    now = [0.0]
    monkeypatch.setattr(simdevice.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(simdevice.time, "sleep", lambda s: now.__setitem__(0, now[0] + s))
    counts = np.full((2000, 6), 512, np.int16)
    data, result = frame_bytes(counts, radio_id=1, seed=3, loss_rate=0.2)
    writes = []

    class Link:
        def write(self, chunk):
            writes.append((now[0], len(chunk) // 20))

        def flush(self):
            pass

    simdevice.stream(Link(), data, 20, fs=162.0, speed=1.0, sample_index=result.sent)
    first = np.cumsum([0] + [n for _, n in writes[:-1]])
    due = result.sent[first] / 162.0
    assert np.allclose([t for t, _ in writes], due, atol=1e-9)
    assert writes[-1][0] == pytest.approx(result.sent[first[-1]] / 162.0) and result.sent[-1] > len(result.sent)
