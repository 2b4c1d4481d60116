"""Compression of frame chunks.

Encoding ``dzz1``: the ``(n, channels)`` int16 counts are delta-encoded along
time (first row against zero), zig-zag mapped to uint16, split into a plane
of low bytes and a plane of high bytes (each channel-major) and compressed
with zlib.  Decoding yields the little-endian int16 array exactly.
"""

from __future__ import annotations

import zlib

import numpy as np

ENCODING = "dzz1"
MAX_CHUNK_FRAMES = 4096
ZLIB_LEVEL = 6


def encode_counts(counts: np.ndarray) -> bytes:
    """Compress an ``(n, channels)`` integer array of 10-bit counts."""
    x = np.asarray(counts, dtype="<i2")
    d = np.diff(x, axis=0, prepend=np.zeros((1, x.shape[1]), dtype="<i2")).astype("<i2")
    z = ((d << 1) ^ (d >> 15)).view("<u2").T
    planes = np.concatenate([(z & 0xFF).astype(np.uint8).ravel(), (z >> 8).astype(np.uint8).ravel()])
    return zlib.compress(planes.tobytes(), ZLIB_LEVEL)


def decode_counts(data: bytes, n_frames: int, n_channels: int, out: np.ndarray | None = None) -> np.ndarray:
    """Inverse of :func:`encode_counts`: an ``(n_frames, n_channels)`` int16 array.

    With ``out`` (an int16 array of that shape, e.g. rows of a larger
    array) the running sum is written there directly, without a copy.
    """
    planes = np.frombuffer(zlib.decompress(data), dtype=np.uint8)
    size = n_frames * n_channels
    if planes.size != 2 * size:
        raise ValueError(f"chunk holds {planes.size // 2} values, expected {size}")
    z = planes[size:].astype(np.uint16)
    z <<= 8
    z |= planes[:size]
    d = z >> 1
    d ^= 0 - (z & 1)  # zig-zag back: 0 or 0xFFFF
    return np.cumsum(d.view(np.int16).reshape(n_channels, n_frames).T, axis=0, dtype=np.int16, out=out)
