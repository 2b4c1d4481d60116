"""Load generator of the reliability suite: many simulated boards on a few radio links.

Stands in for N ``carewatch sim-device`` processes: one process encodes the
radio frames (``carewatch.ingest.radio`` codec, the same bytes a board
sends) of every board of its links in real time at 162 Hz, interleaved frame
by frame as a base station hears them, with seeded loss and one-bit
corruption, and writes them into pseudo-terminals (``PtyLink``, the slave end
published as a symlink for a ``carewatch gateway --serial PATH``).  Writes
are non-blocking with a per-link backlog, so a dead gateway only fills its
own link (the kernel keeps the bytes; the slave stays open here).

Usage: ``python loadgen.py CONFIG.json``; the config names the sample bank
(``.npz`` of ``(n, 6)`` int16 recordings), the links and their boards
(``radio_id``, ``bank``, ``offset``, ``seq0``, ``seed``), ``duration_s``,
``loss_rate``, ``corrupt_rate`` and ``report``.  After ``duration_s`` it
drains the backlogs, writes the report (``.npz``: per board the sample
indices written intact) and keeps the links open until SIGTERM.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from carewatch.ingest.radio import CRC_TABLE, SYNC, encode_frames
from carewatch.ingest.simdevice import PtyLink

FS = 162.0
TICK_S = 0.05


def encode_many(radio_id: np.ndarray, seq: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Two-sensor radio frames ``(n, 20)`` for rows of different boards (``encode_frames`` vectorised over boards)."""
    n = len(seq)
    packed = np.zeros(n, dtype=np.uint64)
    c = counts.astype(np.uint64)
    for k in range(6):
        packed |= c[:, k] << np.uint64(10 * k)
    body = np.zeros((n, 16), dtype=np.uint8)
    body[:, 0:4] = radio_id.astype("<u4").view(np.uint8).reshape(n, 4)
    body[:, 5] = 2
    body[:, 6:8] = (seq % 65536).astype("<u2").view(np.uint8).reshape(n, 2)
    body[:, 8:] = packed.astype("<u8").view(np.uint8).reshape(n, 8)
    crc = np.full(n, 0xFFFF, dtype=np.uint16)
    for col in body.T:
        crc = (crc << 8) ^ CRC_TABLE[(crc >> 8) ^ col]
    out = np.empty((n, 20), dtype=np.uint8)
    out[:, 0:2] = np.frombuffer(SYNC, np.uint8)
    out[:, 2:18] = body
    out[:, 18:20] = crc.astype("<u2").view(np.uint8).reshape(n, 2)
    return out


class Link:
    def __init__(self, spec: dict, bank: list[np.ndarray], n_total: int, loss: float, corrupt: float) -> None:
        self.pty = PtyLink(Path(spec["path"]))
        os.set_blocking(self.pty.master, False)
        self.boards = spec["boards"]
        self.radio = np.array([b["radio_id"] for b in self.boards], dtype=np.uint32)
        self.seq0 = np.array([b["seq0"] for b in self.boards], dtype=np.int64)
        self.offset = np.array([b["offset"] for b in self.boards], dtype=np.int64)
        self.bank_of = np.array([b["bank"] for b in self.boards], dtype=np.int64)
        self.bank = bank
        m = len(self.boards)
        self.lost = np.zeros((m, n_total), dtype=bool)
        self.bad = np.zeros((m, n_total), dtype=bool)
        self.flip_byte = np.zeros((m, n_total), dtype=np.uint8)
        self.flip_bit = np.zeros((m, n_total), dtype=np.uint8)
        for j, b in enumerate(self.boards):  # decided per frame up front: independent of timing
            rng = np.random.default_rng(np.random.SeedSequence([b["seed"], b["radio_id"], 0x10AD]))
            self.lost[j] = rng.random(n_total) < loss
            self.bad[j] = (rng.random(n_total) < corrupt) & ~self.lost[j]
            self.flip_byte[j] = rng.integers(0, 20, n_total)
            self.flip_bit[j] = 1 << rng.integers(0, 8, n_total)
        self.sent = 0  # sample index reached by every board of the link
        self.backlog = bytearray()
        self.max_backlog = 0
        self.bytes_written = 0

    def counts(self, i0: int, i1: int) -> np.ndarray:
        """``(m, i1 - i0, 6)`` counts of every board for sample indices ``[i0, i1)``."""
        idx = np.arange(i0, i1)
        out = np.empty((len(self.boards), i1 - i0, 6), dtype=np.int16)
        for k in np.unique(self.bank_of):
            rec = self.bank[k]
            rows = np.flatnonzero(self.bank_of == k)
            out[rows] = rec[(self.offset[rows, None] + idx[None, :]) % len(rec)]
        return out

    def generate(self, upto: int) -> None:
        if upto <= self.sent:
            return
        i0, i1 = self.sent, upto
        m, k = len(self.boards), upto - self.sent
        counts = self.counts(i0, i1).transpose(1, 0, 2).reshape(k * m, 6)  # frame-major: interleaved boards
        idx = np.repeat(np.arange(i0, i1), m)
        board = np.tile(np.arange(m), k)
        frames = encode_many(self.radio[board], self.seq0[board] + idx, counts)
        bad = self.bad[board, idx]
        rows = np.flatnonzero(bad)
        frames[rows, self.flip_byte[board[rows], idx[rows]]] ^= self.flip_bit[board[rows], idx[rows]]
        keep = ~self.lost[board, idx]
        self.backlog += frames[keep].tobytes()
        self.sent = upto

    def pump(self) -> None:
        while self.backlog:
            try:
                n = os.write(self.pty.master, self.backlog[:65536])
            except BlockingIOError:
                break
            del self.backlog[:n]
            self.bytes_written += n
        self.max_backlog = max(self.max_backlog, len(self.backlog))

    def intact(self) -> list[np.ndarray]:
        return [np.flatnonzero(~self.lost[j, : self.sent] & ~self.bad[j, : self.sent]) for j in range(len(self.boards))]


def main(config_path: str) -> int:
    cfg = json.loads(Path(config_path).read_text())
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(1))
    bank_file = np.load(cfg["bank"])
    bank = [bank_file[f"rec{i}"] for i in range(len(bank_file.files))]
    n_total = int(cfg["duration_s"] * FS) + 1
    links = [Link(spec, bank, n_total, cfg["loss_rate"], cfg["corrupt_rate"]) for spec in cfg["links"]]
    # the vectorised encoder writes exactly the codec's bytes
    lk = links[0]
    ref = encode_frames(int(lk.radio[0]), 0, lk.seq0[0] + np.arange(5), lk.counts(0, 5)[0])
    assert ref == encode_many(np.repeat(lk.radio[:1], 5), lk.seq0[0] + np.arange(5), lk.counts(0, 5)[0]).tobytes()
    Path(cfg["ready"]).write_text("ready")
    t0 = time.monotonic()
    lag_max = 0.0
    while not stopping:
        now = time.monotonic()
        upto = min(n_total - 1, int((now - t0) * FS))
        for link in links:
            link.generate(upto)
            link.pump()
        lag_max = max(lag_max, time.monotonic() - now)
        if upto >= n_total - 1:
            break
        time.sleep(max(0.0, TICK_S - (time.monotonic() - now)))
    elapsed = time.monotonic() - t0
    t_end = time.monotonic()
    deadline = time.monotonic() + float(cfg.get("drain_s", 120))
    while any(link.backlog for link in links) and time.monotonic() < deadline and not stopping:
        for link in links:
            link.pump()
        time.sleep(0.01)
    drained = not any(link.backlog for link in links)
    drain_s = time.monotonic() - t_end  # how far behind real time the gateways were reading at the end
    arrays = {}
    for link in links:
        for b, intact in zip(link.boards, link.intact()):
            arrays[f"r{b['radio_id']}"] = intact
    summary = {
        "elapsed_s": elapsed,
        "frames_per_board": links[0].sent,
        "drained": drained,
        "tick_lag_max_s": lag_max,
        "drain_s": drain_s,
        "max_backlog_bytes": max(link.max_backlog for link in links),
        "bytes_written": sum(link.bytes_written for link in links),
        "frames_generated": sum(link.sent * len(link.boards) for link in links),
        "frames_lost": int(sum(link.lost[:, : link.sent].sum() for link in links)),
        "frames_corrupted": int(sum(link.bad[:, : link.sent].sum() for link in links)),
    }
    tmp = Path(cfg["report"] + ".tmp.npz")
    np.savez(tmp, summary=np.array(json.dumps(summary)), **arrays)
    os.replace(tmp, cfg["report"])
    while not stopping:  # keep the links open: the gateways drain what the kernel still holds
        time.sleep(0.1)
    for link in links:
        link.pty.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
