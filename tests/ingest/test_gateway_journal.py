"""The gateway spool (journal): segments, torn records, checkpoints, pruning; unknown boards."""

from __future__ import annotations

import os
import time

import numpy as np

from carewatch.ingest.gateway import Gateway, GatewayConfig
from carewatch.ingest.journal import Journal, Position
from carewatch.ingest.radio import encode_frames
from carewatch.ingest.sinks import DatabaseSink


def test_records_across_segments_and_pruning(tmp_path):
    j = Journal(tmp_path, segment_bytes=1000)
    j.open_writer()
    payloads = [bytes([i]) * (50 + i) for i in range(60)]
    for i, p in enumerate(payloads):
        j.append(1000.0 + i, p)
    assert len(j.segments()) > 3
    got, pos = [], j.start()
    while True:
        records, pos = j.read(pos, max_bytes=300)
        if not records:
            break
        got += records
    assert [d for _, d in got] == payloads and [t for t, _ in got] == [1000.0 + i for i in range(60)]
    assert j.backlog_bytes(pos) == 0
    j.save_checkpoint(pos, {"parser": {}, "tracker": {}})
    j.prune(pos)
    assert j.segments() == [pos.segment]
    assert j.load_checkpoint()["offset"] == pos.offset
    j.close_writer()


def test_capped_journal_drops_the_oldest_segments_and_the_reader_skips_them(tmp_path, caplog):
    j = Journal(tmp_path, segment_bytes=1000, max_bytes=3000)
    j.open_writer()
    payloads = [i.to_bytes(2, "big") * 40 for i in range(100)]  # 80 bytes + 12 of header each
    for i, p in enumerate(payloads):
        j.append(float(i), p)
    sizes = [os.path.getsize(tmp_path / f"journal-{n:08d}.log") for n in j.segments()]
    assert sum(sizes) <= 3000 + 1000 and j.segments()[0] > 1
    assert j.dropped_bytes == 100 * 92 - sum(sizes)
    assert "dropped the oldest segment" in caplog.text
    got, pos = [], Position(1, 276)  # a checkpoint inside a segment that is gone
    while True:
        records, pos = j.read(pos)
        if not records:
            break
        got += records
    n_kept = sum(sizes) // 92
    assert [d for _, d in got] == payloads[-n_kept:]  # the newest, contiguous up to the last read
    j.close_writer()


def test_capped_journal_with_a_forwarder_keeping_up_drops_nothing(tmp_path, caplog):
    j = Journal(tmp_path, segment_bytes=1000, max_bytes=3000)
    j.open_writer()
    got, pos = [], j.start()
    for i in range(200):
        j.append(float(i), i.to_bytes(2, "big") * 40)
        if i % 5 == 4:  # a forwarder a few reads behind, checkpointing what it delivered
            records, pos = j.read(pos)
            while records:
                got += records
                records, pos = j.read(pos)
            j.save_checkpoint(pos, {})
            j.prune(pos)
    assert len(got) == 200 and j.dropped_bytes == 0 and "dropped" not in caplog.text
    j.close_writer()


def test_torn_tail_record_is_cut_on_reopen(tmp_path):
    j = Journal(tmp_path)
    j.open_writer()
    j.append(1.0, b"complete")
    j.close_writer()
    path = tmp_path / "journal-00000001.log"
    with open(path, "ab") as fh:  # a writer killed in the middle of a record
        fh.write(b"\x00" * 7)
    j = Journal(tmp_path)
    j.open_writer()
    j.append(2.0, b"next")
    records, _ = j.read(Position(1, 0))
    assert records == [(1.0, b"complete"), (2.0, b"next")]
    j.close_writer()
    assert os.path.getsize(path) == 2 * 12 + len(b"complete") + len(b"next")


def test_unknown_board_rejected_known_stored(registered, tmp_path):
    gw = Gateway(GatewayConfig(port="loop://", spool_dir=tmp_path / "spool"), DatabaseSink(registered["url"]))
    counts = np.random.default_rng(0).integers(0, 1024, (100, 6))
    data = encode_frames(0xB0A1, 0, np.arange(100), counts) + encode_frames(0xDEAD, 0, np.arange(100), counts)
    gw._take(gw.parser.feed(data, time.time()))
    assert gw._flush(give_up=True)
    assert (gw.stats.stored, gw.stats.rejected, gw.stats.reasons) == (100, 100, {"unknown_device": 100})
    assert gw.journal.load_checkpoint() is not None
    gw.sink.close()
