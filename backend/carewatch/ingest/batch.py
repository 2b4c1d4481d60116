"""The HTTP ingest batch (``docs/protocol.md``): binary ``application/vnd.carewatch.frames`` and JSON.

Binary, little-endian::

    header  8 bytes: magic "CWB1", version u8 = 1, flags u8 = 0, n_blocks u16
    block  32 bytes: radio_id u32, n_channels u8 (3 or 6), board kind u8 (0: not stated, else the
                     radio code of ``carewatch.signal.boards``: 1 single, 2 pair, 3 imu), 2 reserved bytes (0),
                     start_seq i64, n_frames u32, link_errors u32, start_time_us i64
           then n_frames * n_channels int16 counts, frame-major

A block is a run of consecutive sequence numbers of one board; frame ``i``
was sampled at ``start_time_us / 1e6 + i / sampling_hz`` of that board.
``link_errors`` counts corrupted radio frames the gateway attributed to the
board (a block may carry zero frames to report only those).

JSON: ``{"blocks": [{"radio_id", "start_seq", "start_time" (epoch s or
RFC 3339), "counts": [[c, ...], ...], "link_errors": 0, "kind": "pair"|"single"|"imu" (optional)}]}``.

A block that states its board kind is refused when the registered board is of another kind
(``board_kind_mismatch``): an IMU board's six channels are not a pair's.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from carewatch.signal.boards import BOARDS, BY_RADIO_CODE, BoardKind
from carewatch.timebounds import EARLIEST, LATEST, RANGE_TEXT, BoundedDatetime

MAGIC = b"CWB1"
VERSION = 1
HEADER = struct.Struct("<4sBBH")
BLOCK = struct.Struct("<IBB2xqIIq")
MEDIA_TYPE = "application/vnd.carewatch.frames"
MAX_BLOCKS = 65535
MAX_SEQ = 1 << 53
"""Sequence numbers stay below 2⁵³ (exact in float64, far from int64 overflow): a gateway numbers a
board's first frame ``arrival × fs`` — 6.6·10¹¹ at 162 Hz in 2100, 8.2·10¹² at 2 kHz."""
EARLIEST_US = int(EARLIEST.timestamp()) * 1_000_000
LATEST_US = int(LATEST.timestamp()) * 1_000_000


class MalformedBatch(ValueError):
    """The body cannot be parsed; nothing of it is used."""


class BatchTooLarge(MalformedBatch):
    """The batch holds more frames than one request may carry."""


@dataclass
class Block:
    radio_id: int
    start_seq: int
    start_at: datetime
    counts: np.ndarray  # (n, channels) int16
    link_errors: int = 0
    kind: BoardKind | None = None  # as the frames said; None: not stated (the registered board's)


def encode_binary(blocks: list[Block]) -> bytes:
    """The binary batch for ``blocks``."""
    if len(blocks) > MAX_BLOCKS:
        raise ValueError("too many blocks for one batch")
    parts = [HEADER.pack(MAGIC, VERSION, 0, len(blocks))]
    for b in blocks:
        counts = np.ascontiguousarray(b.counts, dtype="<i2")
        us = round(b.start_at.timestamp() * 1e6)
        code = 0 if b.kind is None else BOARDS[b.kind].radio_code
        parts.append(BLOCK.pack(b.radio_id, counts.shape[1], code, b.start_seq, len(counts), b.link_errors, us))
        parts.append(counts.tobytes())
    return b"".join(parts)


def decode_binary(body: bytes, *, max_frames: int) -> list[Block]:
    """Parse a binary batch; raises :class:`MalformedBatch` naming the problem and its byte offset."""
    if len(body) < HEADER.size:
        raise MalformedBatch(f"truncated header: {len(body)} of {HEADER.size} bytes")
    magic, version, flags, n_blocks = HEADER.unpack_from(body)
    if magic != MAGIC:
        raise MalformedBatch(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION or flags != 0:
        raise MalformedBatch(f"unsupported version {version} / flags {flags}")
    offset = HEADER.size
    blocks: list[Block] = []
    total = 0
    for i in range(n_blocks):
        if offset + BLOCK.size > len(body):
            raise MalformedBatch(f"truncated block header {i} at byte {offset}")
        radio_id, channels, code, start_seq, n, errors, us = BLOCK.unpack_from(body, offset)
        offset += BLOCK.size
        if channels not in (3, 6):
            raise MalformedBatch(f"block {i}: n_channels {channels}, expected 3 or 6")
        if code and code not in BY_RADIO_CODE:
            raise MalformedBatch(
                f"block {i}: board kind {code}, expected 0 (not stated) or one of {sorted(BY_RADIO_CODE)}"
            )
        if start_seq < 0:
            raise MalformedBatch(f"block {i}: negative start_seq")
        if start_seq + n > MAX_SEQ:
            raise MalformedBatch(f"block {i}: start_seq {start_seq} + n_frames {n} beyond 2^53")
        if not EARLIEST_US <= us <= LATEST_US:
            raise MalformedBatch(f"block {i}: start_time_us {us} outside {RANGE_TEXT}")
        total += n
        if total > max_frames:
            raise BatchTooLarge(f"more than {max_frames} frames in one batch")
        size = n * channels * 2
        if offset + size > len(body):
            raise MalformedBatch(f"block {i}: truncated samples, {len(body) - offset} of {size} bytes")
        counts = np.frombuffer(body, dtype="<i2", count=n * channels, offset=offset).reshape(n, channels)
        offset += size
        start_at = datetime.fromtimestamp(us / 1e6, UTC)
        blocks.append(Block(radio_id, start_seq, start_at, counts, errors, BY_RADIO_CODE[code].kind if code else None))
    if offset != len(body):
        raise MalformedBatch(f"{len(body) - offset} trailing bytes after {n_blocks} blocks")
    return blocks


Count = Annotated[int, Field(strict=True, ge=-32768, le=32767)]


class JsonBlock(BaseModel):
    """Integers are JSON integers (``true``, ``1e30`` or ``512.0`` are not counts) within their binary field's range."""

    model_config = ConfigDict(extra="forbid")

    radio_id: int = Field(strict=True, ge=0, lt=1 << 32)
    start_seq: int = Field(strict=True, ge=0, le=MAX_SEQ)
    start_time: BoundedDatetime
    counts: list[list[Count]]
    link_errors: int = Field(default=0, strict=True, ge=0, lt=1 << 32)
    kind: BoardKind | None = None


class JsonBatch(BaseModel):
    model_config = ConfigDict(extra="forbid")

    blocks: list[JsonBlock] = Field(max_length=MAX_BLOCKS)


def decode_json(body: bytes, *, max_frames: int) -> list[Block]:
    """Parse a JSON batch; raises :class:`MalformedBatch` with the first validation error."""
    try:
        batch = JsonBatch.model_validate_json(body)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise MalformedBatch(f"{where}: {err['msg']}" if where else err["msg"]) from None
    if sum(len(b.counts) for b in batch.blocks) > max_frames:
        raise BatchTooLarge(f"more than {max_frames} frames in one batch")
    blocks = []
    for i, b in enumerate(batch.blocks):
        if b.start_seq + len(b.counts) > MAX_SEQ:
            raise MalformedBatch(f"blocks.{i}.start_seq: {b.start_seq} + {len(b.counts)} frames beyond 2^53")
        widths = {len(row) for row in b.counts}
        if len(widths) > 1 or (widths and widths.pop() not in (3, 6)):
            raise MalformedBatch(f"blocks.{i}.counts: every frame needs 3 or 6 counts")
        counts = np.array(b.counts, dtype=np.int64).reshape(len(b.counts), -1) if b.counts else np.zeros((0, 6))
        blocks.append(
            Block(b.radio_id, b.start_seq, b.start_time.astimezone(UTC), counts.astype(np.int16), b.link_errors, b.kind)
        )
    return blocks
