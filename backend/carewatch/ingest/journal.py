"""The gateway's spool: an append-only journal of raw link reads plus a checkpoint.

Every read from the serial port is appended at once, with its gateway
time, as a record ``<f8 time><u4 length><bytes>`` to numbered segment files
``journal-00000001.log``, …  One ``write()`` per record puts the bytes in
the kernel before anything else happens, so a SIGKILL loses nothing the
gateway has read; ``fsync`` runs at most every ``sync_interval_s`` against
power loss.  The forwarder reads records in order from a position and,
once their frames are stored (in the database or acknowledged by the
server), saves a checkpoint — that position plus the parser and sequence
state — atomically.  After a crash the forwarder resumes from the
checkpoint; frames sent again are dropped as duplicates by the idempotent
store.  Segments wholly before the checkpoint are deleted.

With ``max_bytes`` the journal never holds much more than that: when a
long outage of the sink fills it, the oldest segments are dropped (and
logged) so the gateway keeps the newest frames and never fills the disk it
may share with the database.
"""

from __future__ import annotations

import json
import logging
import os
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path

RECORD = struct.Struct("<dI")
SEGMENT_BYTES = 64 * 1024 * 1024
CHECKPOINT = "checkpoint.json"
MIN_SEGMENT_BYTES = 1024 * 1024

log = logging.getLogger(__name__)


@dataclass(frozen=True, order=True)
class Position:
    segment: int
    offset: int


def _segment_name(n: int) -> str:
    return f"journal-{n:08d}.log"


class Journal:
    """Segmented record log in ``directory`` (created if missing)."""

    def __init__(
        self,
        directory: Path,
        *,
        segment_bytes: int = SEGMENT_BYTES,
        sync_interval_s: float = 1.0,
        max_bytes: int | None = None,
    ) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        if max_bytes is not None:  # segments small enough that the cap drops an eighth at a time
            segment_bytes = min(segment_bytes, max(max_bytes // 8, MIN_SEGMENT_BYTES))
        self.segment_bytes = segment_bytes
        self.max_bytes = max_bytes
        self.dropped_bytes = 0
        self._acknowledged = Position(0, 0)  # the checkpoint: what lies before it was forwarded
        self.sync_interval_s = sync_interval_s
        self._fd: int | None = None
        self._segment = 0
        self._size = 0
        self._last_sync = 0.0
        self._lock = threading.Lock()
        self.appended = threading.Condition(self._lock)

    def segments(self) -> list[int]:
        return sorted(int(p.stem.split("-")[1]) for p in self.dir.glob("journal-*.log"))

    # --- writer -----------------------------------------------------------------------------

    def open_writer(self) -> None:
        """Open the newest segment for appending, cutting a torn last record."""
        segs = self.segments()
        self._segment = segs[-1] if segs else 1
        path = self.dir / _segment_name(self._segment)
        good = _complete_length(path) if path.exists() else 0
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        os.ftruncate(self._fd, good)
        self._size = good

    def append(self, t: float, data: bytes) -> None:
        """Append one read; thread-safe with the reader."""
        with self._lock:
            fd = self._fd
            if fd is None:
                raise RuntimeError("Journal.append before open_writer")
            if self._size >= self.segment_bytes:
                os.fsync(fd)
                os.close(fd)
                self._segment += 1
                fd = self._fd = os.open(
                    self.dir / _segment_name(self._segment), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600
                )
                self._size = 0
                self._enforce_cap()
            os.write(fd, RECORD.pack(t, len(data)) + data)
            self._size += RECORD.size + len(data)
            now = time.monotonic()
            if now - self._last_sync > self.sync_interval_s:
                os.fdatasync(fd)
                self._last_sync = now
            self.appended.notify_all()

    def _enforce_cap(self) -> None:
        """Drop the oldest segments while the journal holds more than ``max_bytes`` (never the one written)."""
        if self.max_bytes is None:
            return
        sizes = {n: _size(self.dir / _segment_name(n)) for n in self.segments()}
        total = sum(sizes.values())
        for n in sorted(sizes):
            if total <= self.max_bytes or n >= self._segment:
                break
            (self.dir / _segment_name(n)).unlink(missing_ok=True)
            total -= sizes[n]
            ack = self._acknowledged
            unforwarded = 0 if n < ack.segment else sizes[n] - (ack.offset if n == ack.segment else 0)
            if unforwarded > 0:
                self.dropped_bytes += unforwarded
                log.error(
                    "spool over %d bytes (sink unreachable?): dropped the oldest segment %s with %d bytes of "
                    "link data never forwarded (%d in all)",
                    self.max_bytes,
                    _segment_name(n),
                    unforwarded,
                    self.dropped_bytes,
                )

    def close_writer(self) -> None:
        with self._lock:
            if self._fd is not None:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = None

    # --- reader -----------------------------------------------------------------------------

    def start(self) -> Position:
        """Where reading starts when there is no checkpoint: the oldest segment."""
        segs = self.segments()
        return Position(segs[0] if segs else 1, 0)

    def read(self, pos: Position, max_bytes: int = 4 * 1024 * 1024) -> tuple[list[tuple[float, bytes]], Position]:
        """Complete records from ``pos`` (about ``max_bytes`` at most) and the position after them."""
        while True:
            path = self.dir / _segment_name(pos.segment)
            got, after = _read_records(path, pos, max_bytes)
            if got:
                return got, after
            if not any(s > pos.segment for s in self.segments()):
                return [], pos
            # the writer has moved to a newer segment: this one is final once re-read
            got, after = _read_records(path, pos, max_bytes)
            if got:
                return got, after
            pos = Position(pos.segment + 1, 0)

    def prune(self, pos: Position) -> None:
        """Delete segments wholly before ``pos``."""
        with self._lock:  # not while the writer enforces the cap
            for s in self.segments():
                if s < pos.segment:
                    (self.dir / _segment_name(s)).unlink(missing_ok=True)

    def backlog_bytes(self, pos: Position) -> int:
        """Bytes in the journal after ``pos``."""
        total = 0
        for s in self.segments():
            if s >= pos.segment:
                total += _size(self.dir / _segment_name(s)) - (pos.offset if s == pos.segment else 0)
        return max(total, 0)

    # --- checkpoint -------------------------------------------------------------------------

    def load_checkpoint(self) -> dict | None:
        path = self.dir / CHECKPOINT
        if not path.exists():
            return None
        checkpoint = json.loads(path.read_text())
        self._acknowledged = Position(checkpoint["segment"], checkpoint["offset"])
        return checkpoint

    def save_checkpoint(self, pos: Position, state: dict) -> None:
        """Atomically record that everything before ``pos`` is stored."""
        tmp = self.dir / (CHECKPOINT + ".tmp")
        with open(tmp, "w") as fh:
            json.dump({"segment": pos.segment, "offset": pos.offset, **state}, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.dir / CHECKPOINT)
        self._acknowledged = pos


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _read_records(path: Path, pos: Position, max_bytes: int) -> tuple[list[tuple[float, bytes]], Position]:
    try:
        with open(path, "rb") as fh:
            fh.seek(pos.offset)
            blob = fh.read(max(max_bytes, 1 << 20) + RECORD.size)
    except FileNotFoundError:  # not written yet, or dropped by the cap
        return [], pos
    records, off = [], 0
    while off + RECORD.size <= len(blob):
        t, n = RECORD.unpack_from(blob, off)
        if off + RECORD.size + n > len(blob):
            break
        records.append((t, blob[off + RECORD.size : off + RECORD.size + n]))
        off += RECORD.size + n
        if off >= max_bytes:
            break
    return records, Position(pos.segment, pos.offset + off)


def _complete_length(path: Path) -> int:
    """Length of the prefix of ``path`` made of complete records."""
    size = path.stat().st_size
    off = 0
    with open(path, "rb") as fh:
        while off + RECORD.size <= size:
            fh.seek(off)
            _, n = RECORD.unpack(fh.read(RECORD.size))
            if off + RECORD.size + n > size:
                break
            off += RECORD.size + n
    return off
