"""Radio frame codec and resync, sequence unwrapping and time anchoring, HTTP batch codec."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest

from carewatch.ingest import batch
from carewatch.ingest.radio import FRAME_BYTES, RadioParser, crc16, encode_frames
from carewatch.ingest.timeline import SequenceTracker

T0 = 1_796_112_000.0


def counts(n: int, channels: int = 6, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 1024, (n, channels)).astype(np.int16)


def parse_all(data: bytes, piece: int = 997) -> tuple[RadioParser, list]:
    parser = RadioParser()
    out = [parser.feed(data[i : i + piece], float(i)) for i in range(0, len(data), piece)]
    out.append(parser.feed(b"", 0.0, final=True))
    return parser, out


def cat(out, name):
    return np.concatenate([getattr(o, name) for o in out])


def test_crc_check_value():
    assert crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize("channels", [3, 6])
def test_roundtrip_any_read_size(channels):
    x = counts(500, channels)
    data = encode_frames(0xDEADBEEF, 7, np.arange(65400, 65900), x)
    assert len(data) == 500 * FRAME_BYTES[channels // 3]
    for piece in (1, 19, 4096):
        parser, out = parse_all(data, piece)
        assert np.array_equal(cat(out, "seq16"), np.arange(65400, 65900) % 65536)
        assert np.array_equal(cat(out, "counts")[:, :channels], x)
        assert set(cat(out, "radio_id").tolist()) == {0xDEADBEEF} and set(cat(out, "boot").tolist()) == {7}
        assert parser.stats.crc_errors == 0 and parser.stats.skipped_bytes == 0


def test_resync_after_corruption_and_garbage():
    x = counts(2000)
    data = bytearray(encode_frames(1, 0, np.arange(2000), x))
    rng = np.random.default_rng(3)
    hit = rng.choice(2000, 60, replace=False)
    for f in hit:
        data[f * 20 + int(rng.integers(20))] ^= 1 << int(rng.integers(8))
    data[20 * 1000 : 20 * 1000] = b"\xa5\x5a\x00\x01garbage\xa5"  # noise, including a false sync
    parser, out = parse_all(bytes(data), 333)
    seq = cat(out, "seq16")
    keep = np.setdiff1d(np.arange(2000), hit)
    assert np.array_equal(seq, keep)  # every intact frame, none invented
    assert np.array_equal(cat(out, "counts"), x[keep])
    assert 60 <= parser.stats.crc_errors <= 62
    assert cat(out, "errors").sum() + parser.pending_errors == parser.stats.crc_errors


def test_parser_state_roundtrip():
    data = encode_frames(5, 0, np.arange(100), counts(100))
    a = RadioParser()
    first = a.feed(data[:1010], 1.0)
    b = RadioParser.from_state(a.state())
    rest = b.feed(data[1010:], 2.0, final=True)
    assert np.array_equal(np.concatenate([first.seq16, rest.seq16]), np.arange(100))


def test_unwrap_wraparound_duplicates_and_gaps():
    tr = SequenceTracker(fs=162.0)
    s16 = np.array([65534, 65535, 0, 0, 1, 5, 3, 6]) % 65536
    arrival = T0 + np.arange(len(s16)) / 162.0
    seq = tr.assign(9, np.zeros(len(s16), np.uint8), s16, arrival)
    d = np.diff(seq)
    assert d.tolist() == [1, 1, 0, 1, 4, -2, 3]
    assert seq[0] % 65536 == 65534 and abs(seq[0] / 162.0 - T0) < 65536 / 162.0 / 2
    # continues across calls and across a second wrap
    more = tr.assign(9, np.zeros(3, np.uint8), np.array([7, 8, 9]), arrival[-1] + np.array([0.01, 0.02, 0.03]))
    assert (more - seq[-1]).tolist() == [1, 2, 3]


def test_reboot_moves_past_stored_and_silence_uses_time():
    tr = SequenceTracker(fs=162.0)
    seq = tr.assign(9, np.zeros(100, np.uint8), np.arange(100), T0 + np.arange(100) / 162.0)
    after = tr.assign(9, np.ones(10, np.uint8), np.arange(10), T0 + 5 + np.arange(10) / 162.0)
    assert after[0] > seq.max() and np.all(np.diff(after) == 1)
    # 10 minutes of silence: more than a 16-bit wrap; the clock picks the right turn
    last = int(after[-1])
    t_back = tr.time_of(9, last) + 600.0
    expected = last + round(600.0 * 162.0)
    back = tr.assign(9, np.ones(1, np.uint8), np.array([expected % 65536]), np.array([t_back + 0.05]))
    assert back[0] == expected


def test_time_anchor_ignores_arrival_jitter():
    tr = SequenceTracker(fs=162.0)
    rng = np.random.default_rng(1)
    n = 162 * 60
    sampled = T0 + np.arange(n) / 162.0
    seq16 = np.arange(n) % 65536
    seqs = []
    for a in range(0, n, 81):  # half-second reads, 20-200 ms radio + USB latency
        b = min(a + 81, n)
        arrival = np.full(b - a, sampled[b - 1] + rng.uniform(0.02, 0.2))
        seqs.append(tr.assign(1, np.zeros(b - a, np.uint8), seq16[a:b], arrival))
    seq = np.concatenate(seqs)
    t = np.array([tr.time_of(1, int(s)) for s in seq[-10:]])
    assert np.all(np.abs(t - sampled[-10:] - 0.02) < 0.03)


def test_binary_batch_roundtrip_and_errors():
    at = datetime.fromtimestamp(T0, UTC)
    blocks = [
        batch.Block(7, 10, at, counts(50), 2),
        batch.Block(8, 0, at, counts(3, 3), 0),
        batch.Block(9, 5, at, counts(0), 4),
    ]
    body = batch.encode_binary(blocks)
    back = batch.decode_binary(body, max_frames=100)
    assert [(b.radio_id, b.start_seq, len(b.counts), b.link_errors) for b in back] == [
        (7, 10, 50, 2),
        (8, 0, 3, 0),
        (9, 5, 0, 4),
    ]
    assert np.array_equal(back[0].counts, blocks[0].counts) and back[0].start_at == at
    for bad, msg in [
        (body[:5], "truncated header"),
        (b"XXXX" + body[4:], "bad magic"),
        (batch.encode_binary(blocks[:1])[:-7], "truncated samples"),
        (body + b"\0", "trailing"),
        (body[:8], "truncated block header"),
    ]:
        with pytest.raises(batch.MalformedBatch, match=msg):
            batch.decode_binary(bad, max_frames=100)
    with pytest.raises(batch.MalformedBatch, match="more than"):
        batch.decode_binary(body, max_frames=10)


def test_json_batch():
    body = b'{"blocks": [{"radio_id": 7, "start_seq": 3, "start_time": 1796112000.5, "counts": [[1,2,3,4,5,6],[7,8,9,10,11,12]]}]}'
    (b,) = batch.decode_json(body, max_frames=10)
    assert b.counts.shape == (2, 6) and b.start_at.timestamp() == 1796112000.5
    for bad in [
        b"{",
        b'{"blocks": [{"radio_id": -1}]}',
        b'{"blocks": [{"radio_id": 1, "start_seq": 0, "start_time": 0, "counts": [[1, 2]]}]}',
    ]:
        with pytest.raises(batch.MalformedBatch):
            batch.decode_json(bad, max_frames=10)


def test_complete_frame_is_emitted_without_waiting_for_more_bytes():
    one = encode_frames(2, 0, np.arange(1), counts(1, 3))
    parser = RadioParser()
    assert len(parser.feed(one[:-1], 1.0)) == 0
    got = parser.feed(one[-1:] + b"\xa5", 2.0)  # the frame, then half a sync
    assert len(got) == 1 and got.arrival[0] == 2.0 and parser.tail == b"\xa5"


def test_feed_records_times_each_frame_by_its_read():
    data = encode_frames(3, 0, np.arange(4), counts(4))
    parser = RadioParser()
    got = parser.feed_records([(1.0, data[:30]), (2.0, data[30:50]), (3.0, data[50:])])
    assert got.seq16.tolist() == [0, 1, 2, 3] and got.arrival.tolist() == [1.0, 2.0, 3.0, 3.0]


def test_assign_many_matches_per_board_assignment():
    rng = np.random.default_rng(5)
    a, b = SequenceTracker(), SequenceTracker()
    t = T0
    seq16 = {r: int(rng.integers(65536)) for r in range(6)}
    boot = dict.fromkeys(range(6), 0)
    for step in range(40):  # batches of interleaved boards with loss, repeats, reboots and silences
        rid, bt, s16, arr = [], [], [], []
        for _ in range(300):
            r = int(rng.integers(6))
            if rng.random() < 0.003:
                boot[r] += 1
                seq16[r] = 0
            seq16[r] = (seq16[r] + int(rng.choice([0, 1, 1, 1, 3, 40]))) % 65536
            t += 1 / 300
            rid.append(r), bt.append(boot[r]), s16.append(seq16[r]), arr.append(t)
        if step == 20:
            t += 500.0  # everyone silent for longer than a wrap
        rid, bt, s16, arr = (np.array(v) for v in (rid, bt, s16, arr))
        many = a.assign_many(rid.astype(np.uint32), bt.astype(np.uint8), s16, arr)
        for r in np.unique(rid):
            m = rid == r
            assert np.array_equal(many[m], b.assign(int(r), bt[m].astype(np.uint8), s16[m], arr[m]))
    assert a.state() == b.state()
