"""All SQL of CareWatch storage: registration, assignments, calibrations,
API keys, idempotent frame ingest, gaps, frame reads and retention.

Functions take an open :class:`~sqlalchemy.orm.Session` and leave committing
to the caller, so that one request is one transaction."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any, cast

import numpy as np
from sqlalchemy import CursorResult, delete, func, insert, select, update
from sqlalchemy.orm import Session

from carewatch.devices.models import Device
from carewatch.ingest.models import ApiKey, FrameChunk, IngestGap
from carewatch.signal.boards import BoardKind, board_spec
from carewatch.store.codec import ENCODING, MAX_CHUNK_FRAMES, decode_counts, encode_counts
from carewatch.store.models import utcnow

API_KEY_PREFIX = "cw"


def _hash_secret(pepper: bytes, secret: str) -> str:
    return hmac.new(pepper, secret.encode(), hashlib.sha256).hexdigest()


def create_api_key(
    session: Session, pepper: bytes, *, device_id: int | None = None, label: str = ""
) -> tuple[ApiKey, str]:
    """A new key (for one device, or a gateway key when ``device_id`` is None) and its plaintext."""
    key_id = secrets.token_hex(6)
    secret = secrets.token_urlsafe(32)
    key = ApiKey(key_id=key_id, secret_hash=_hash_secret(pepper, secret), device_id=device_id, label=label)
    session.add(key)
    session.flush()
    return key, f"{API_KEY_PREFIX}_{key_id}_{secret}"


def authenticate_api_key(session: Session, pepper: bytes, token: str) -> ApiKey | None:
    """The live key matching ``token``, or None (constant-time comparison)."""
    parts = token.split("_", 2)
    if len(parts) != 3 or parts[0] != API_KEY_PREFIX:
        return None
    key = session.scalar(select(ApiKey).where(ApiKey.key_id == parts[1], ApiKey.revoked_at.is_(None)))
    if key is None or not hmac.compare_digest(key.secret_hash, _hash_secret(pepper, parts[2])):
        return None
    return key


def revoke_api_key(session: Session, key_id: str) -> bool:
    result = session.execute(
        update(ApiKey).where(ApiKey.key_id == key_id, ApiKey.revoked_at.is_(None)).values(revoked_at=utcnow())
    )
    return cast(CursorResult[Any], result).rowcount > 0


@dataclass
class FrameRun:
    """Consecutive frames ``start_seq, start_seq + 1, ...`` of one board; frame 0 sampled at ``start_at``."""

    start_seq: int
    start_at: datetime
    counts: np.ndarray  # (n, channels) counts 0..1023

    @property
    def end_seq(self) -> int:
        return self.start_seq + len(self.counts)


@dataclass
class RunOutcome:
    stored: int
    duplicate: int


@dataclass
class _Span:
    start: int
    end: int
    start_at: datetime
    fs: float

    def time_of(self, seq: int) -> datetime:
        return self.start_at + timedelta(seconds=(seq - self.start) / self.fs)


def _uncovered(start: int, n: int, covered: list[tuple[int, int]]) -> np.ndarray:
    mask = np.ones(n, dtype=bool)
    for a, b in covered:
        if a < start + n and b > start:
            mask[max(a - start, 0) : min(b - start, n)] = False
    return mask


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    return [(int(edges[i]), int(edges[i + 1])) for i in range(0, len(edges), 2)]


def _chunk_spans(
    session: Session, device_id: int, where: Sequence[Any], order: Any = None, limit: int | None = None
) -> list[_Span]:
    q = select(FrameChunk.start_seq, FrameChunk.end_seq, FrameChunk.start_at, FrameChunk.sampling_hz).where(
        FrameChunk.device_id == device_id, *where
    )
    if order is not None:
        q = q.order_by(order)
    if limit is not None:
        q = q.limit(limit)
    return [_Span(*row) for row in session.execute(q)]


def ingest_runs(
    session: Session, runs_by_device: Mapping[int, Sequence[FrameRun]], *, chunk_frames: int = 1024
) -> dict[int, list[RunOutcome]]:
    """Store the frames not stored yet, for several boards at once; idempotent on ``(device, seq)``.

    The device rows are locked in id order (PostgreSQL; SQLite holds its
    write lock), so concurrent ingests of one board serialise.  Frames whose
    sequence number is already stored, or repeated within the call, count as
    duplicates.  Frames newer than everything stored (the streaming case)
    need no reads; late frames re-read the chunks around them and recompute
    the gaps there.  All chunks and gaps are inserted in one statement each.
    """
    chunk_frames = min(chunk_frames, MAX_CHUNK_FRAMES)
    ids = sorted(runs_by_device)
    locked = session.execute(select(*_BOARD_COLUMNS).where(Device.id.in_(ids)).order_by(Device.id).with_for_update())
    devices = {row.id: _Board(*row) for row in locked}
    now = utcnow()
    rows: list[dict[str, Any]] = []
    gaps: list[dict[str, Any]] = []
    result: dict[int, list[RunOutcome]] = {}
    for device_id in ids:
        device = devices[device_id]
        runs = runs_by_device[device_id]
        result[device_id] = outcomes = [RunOutcome(0, 0) for _ in runs]
        live = [r for r in runs if len(r.counts)]
        if not live:
            continue
        lo = min(r.start_seq for r in live)
        hi = max(r.end_seq for r in live)
        appending = device.last_seq is None or lo > device.last_seq
        existing = (
            []
            if appending
            else _chunk_spans(
                session,
                device_id,
                [FrameChunk.start_seq < hi, FrameChunk.start_seq >= lo - MAX_CHUNK_FRAMES, FrameChunk.end_seq > lo],
            )
        )
        covered = [(sp.start, sp.end) for sp in existing]
        new_spans: list[_Span] = []
        for run, outcome in zip(runs, outcomes):
            if not len(run.counts):
                continue
            mask = _uncovered(run.start_seq, len(run.counts), covered)
            outcome.stored = int(mask.sum())
            outcome.duplicate = len(run.counts) - outcome.stored
            for i, j in _segments(mask):
                for k in range(i, j, chunk_frames):
                    m = min(k + chunk_frames, j)
                    span = _Span(
                        run.start_seq + k,
                        run.start_seq + m,
                        run.start_at + timedelta(seconds=k / device.sampling_hz),
                        device.sampling_hz,
                    )
                    rows.append(
                        {
                            "device_id": device_id,
                            "start_seq": span.start,
                            "end_seq": span.end,
                            "start_at": span.start_at,
                            "end_at": span.time_of(span.end),
                            "sampling_hz": span.fs,
                            "n_channels": run.counts.shape[1],
                            "encoding": ENCODING,
                            "data": encode_counts(run.counts[k:m]),
                            "received_at": now,
                        }
                    )
                    new_spans.append(span)
            covered.append((run.start_seq, run.end_seq))
        if new_spans:
            if appending:
                gaps += _append_gaps(device, new_spans)
            else:
                gaps += _recompute_gaps(session, device_id, lo, hi, existing + new_spans)
            last = max(new_spans, key=lambda sp: sp.end)
            if device.last_seq is None or last.end - 1 > device.last_seq:
                device.last_seq = last.end - 1
            # the newest sample instant, whatever its sequence number: an old block (or a board whose
            # numbering restarted lower) never moves it back; the future is bounded by the ingest check
            newest = max(sp.time_of(sp.end - 1) for sp in new_spans)
            if device.last_frame_at is None or newest > _aware(device.last_frame_at):
                device.last_frame_at = newest
        device.frames_stored += sum(o.stored for o in outcomes)
        device.frames_duplicate += sum(o.duplicate for o in outcomes)
    if rows:
        session.execute(insert(FrameChunk), rows)
    if gaps:
        session.execute(insert(IngestGap), gaps)
    if devices:  # the rows are locked: new totals computed here are exact
        session.execute(update(Device), [vars(d) for d in devices.values()])
    return result


@dataclass
class _Board:
    """The ingest state of a locked device row."""

    id: int
    sampling_hz: float
    last_seq: int | None
    last_frame_at: datetime | None
    frames_stored: int
    frames_duplicate: int


_BOARD_COLUMNS = (
    Device.id,
    Device.sampling_hz,
    Device.last_seq,
    Device.last_frame_at,
    Device.frames_stored,
    Device.frames_duplicate,
)


RESET_SLACK_S = 300.0


"""Clock disagreement tolerated between a sequence jump and the time it claims (see :func:`is_reset`)."""


RESET_DRIFT = 0.01


"""…plus this fraction of the elapsed time (gateway clocks slew at most 0.1 %)."""


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def is_reset(missing: int, fs: float, elapsed_s: float) -> bool:
    """Whether ``missing`` sequence numbers between two frames ``elapsed_s`` apart are a numbering reset, not lost frames.

    Sequence numbers and sample times come from one clock (``t = offset + seq / fs``,
    ``docs/protocol.md`` section 2): frames really lost leave a sequence jump that
    matches the time that passed, within the gateways' clock disagreement.  A jump
    claiming more frames than could have been sampled in the time between the two
    frames (10¹² frames within a second, or a numbering that went back below older
    frames) is a board or gateway that restarted its numbering: it is not recorded
    as a gap.
    """
    return missing / fs > max(elapsed_s, 0.0) * (1 + RESET_DRIFT) + RESET_SLACK_S


def _gap_rows(device_id: int, spans: list[_Span]) -> list[dict[str, Any]]:
    """Gaps between sorted spans (numbering resets, :func:`is_reset`, are not gaps)."""
    gaps = []
    reach = spans[0]
    for span in spans[1:]:
        if span.start > reach.end and not is_reset(
            span.start - reach.end, reach.fs, (_aware(span.start_at) - _aware(reach.time_of(reach.end))).total_seconds()
        ):
            gaps.append(
                {
                    "device_id": device_id,
                    "start_seq": reach.end,
                    "end_seq": span.start,
                    "start_at": reach.time_of(reach.end),
                    "end_at": span.start_at,
                }
            )
        if span.end > reach.end:
            reach = span
    return gaps


def _append_gaps(device: _Board, new_spans: list[_Span]) -> list[dict[str, Any]]:
    """Gaps for frames all newer than the device's newest stored frame (no stored gap changes)."""
    spans = sorted(new_spans, key=lambda sp: sp.start)
    if device.last_seq is not None and device.last_frame_at is not None:  # set together by ingest_runs
        spans.insert(0, _Span(device.last_seq, device.last_seq + 1, device.last_frame_at, device.sampling_hz))
    return _gap_rows(device.id, spans)


def _recompute_gaps(session: Session, device_id: int, lo: int, hi: int, inside: list[_Span]) -> list[dict[str, Any]]:
    """Delete the stored gaps between the chunks around ``[lo, hi)`` and return the new ones."""
    prev = _chunk_spans(
        session, device_id, [FrameChunk.start_seq < lo, FrameChunk.end_seq <= lo], FrameChunk.start_seq.desc(), 1
    )
    nxt = _chunk_spans(session, device_id, [FrameChunk.start_seq >= hi], FrameChunk.start_seq, 1)
    spans = sorted(prev + inside + nxt, key=lambda sp: sp.start)
    session.execute(
        delete(IngestGap).where(
            IngestGap.device_id == device_id, IngestGap.start_seq >= spans[0].start, IngestGap.start_seq < spans[-1].end
        )
    )
    return _gap_rows(device_id, spans)


def add_ingest_errors(session: Session, device_id: int, *, crc_errors: int = 0, rejected: int = 0) -> None:
    """Count corrupted radio frames and rejected frames against a board."""
    if crc_errors or rejected:
        session.execute(
            update(Device)
            .where(Device.id == device_id)
            .values(crc_errors=Device.crc_errors + crc_errors, frames_rejected=Device.frames_rejected + rejected)
        )


def list_gaps(
    session: Session, device_id: int, start_at: datetime | None = None, end_at: datetime | None = None
) -> list[IngestGap]:
    q = select(IngestGap).where(IngestGap.device_id == device_id)
    if start_at is not None:
        q = q.where(IngestGap.end_at > start_at)
    if end_at is not None:
        q = q.where(IngestGap.start_at < end_at)
    return list(session.scalars(q.order_by(IngestGap.start_seq)))


@dataclass
class Frames:
    """Frames of one board in sequence order: ``seq`` (n,), ``t`` epoch seconds (n,), ``counts`` (n, channels)."""

    seq: np.ndarray
    t: np.ndarray
    counts: np.ndarray
    chunks: int = 0  # chunk rows read (``windows.repository.load_window_frames``: a window's ``chunks_seen``)


def chunks_between(session: Session, device_id: int, start_at: datetime, end_at: datetime) -> list[FrameChunk]:
    """Chunks of a board overlapping ``[start_at, end_at)`` in sequence order."""
    return list(
        session.scalars(
            select(FrameChunk)
            .where(FrameChunk.device_id == device_id, FrameChunk.start_at < end_at, FrameChunk.end_at > start_at)
            .order_by(FrameChunk.start_seq)
        )
    )


def load_frames(session: Session, device_id: int, start_at: datetime, end_at: datetime) -> Frames:
    """Decoded frames of a board sampled in ``[start_at, end_at)``."""
    seqs, times, counts = [], [], []
    t0, t1 = start_at.timestamp(), end_at.timestamp()
    kind = session.scalar(select(Device.kind).where(Device.id == device_id))
    n_channels = board_spec(kind or BoardKind.PAIR).n_channels
    for chunk in chunks_between(session, device_id, start_at, end_at):
        n = chunk.n_frames
        t = chunk.start_at.timestamp() + np.arange(n) / chunk.sampling_hz
        keep = (t >= t0) & (t < t1)
        seqs.append(chunk.start_seq + np.arange(n)[keep])
        times.append(t[keep])
        counts.append(decode_counts(chunk.data, n, chunk.n_channels)[keep])
    if not seqs:
        return Frames(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, n_channels), np.int16))
    return Frames(np.concatenate(seqs), np.concatenate(times), np.concatenate(counts))


def mark_analysed(session: Session, device_id: int, start_at: datetime, end_at: datetime) -> int:
    """Mark the chunks lying wholly in ``[start_at, end_at)`` as analysed; returns how many."""
    result = session.execute(
        update(FrameChunk)
        .where(FrameChunk.device_id == device_id, FrameChunk.start_at >= start_at, FrameChunk.end_at <= end_at)
        .values(analysed_at=utcnow())
    )
    return cast(CursorResult[Any], result).rowcount


def purge_analysed_frames(session: Session, older_than: datetime, *, limit: int | None = None) -> int:
    """Delete raw chunks that ended before ``older_than`` and have been analysed.

    With ``limit`` at most that many (the oldest first), so that a large
    purge can run as a series of short transactions.
    """
    which = (FrameChunk.end_at < older_than, FrameChunk.analysed_at.is_not(None))
    if limit is None:
        return cast(CursorResult[Any], session.execute(delete(FrameChunk).where(*which))).rowcount
    ids = select(FrameChunk.id).where(*which).order_by(FrameChunk.end_at).limit(limit)
    return cast(CursorResult[Any], session.execute(delete(FrameChunk).where(FrameChunk.id.in_(ids)))).rowcount


def storage_stats(session: Session) -> dict[str, float]:
    """Frames stored, compressed bytes, and bytes per frame over all chunks."""
    frames, nbytes, chunks = session.execute(
        select(
            func.coalesce(func.sum(FrameChunk.end_seq - FrameChunk.start_seq), 0),
            func.coalesce(func.sum(func.length(FrameChunk.data)), 0),
            func.count(FrameChunk.id),
        )
    ).one()
    frames, nbytes = int(frames), int(nbytes)
    return {
        "frames": frames,
        "chunks": int(chunks),
        "payload_bytes": nbytes,
        "bytes_per_frame": nbytes / frames if frames else 0.0,
    }


def gap_totals(session: Session, device_id: int) -> tuple[int, int]:
    """(number of gaps, frames missing) of a board."""
    n, missing = session.execute(
        select(func.count(IngestGap.id), func.coalesce(func.sum(IngestGap.end_seq - IngestGap.start_seq), 0)).where(
            IngestGap.device_id == device_id
        )
    ).one()
    return int(n), int(missing)


def api_keys(session: Session, device_id: int | None = None, *, gateway: bool = False) -> list[ApiKey]:
    q = select(ApiKey).order_by(ApiKey.id)
    q = q.where(ApiKey.device_id.is_(None)) if gateway else q.where(ApiKey.device_id == device_id)
    return list(session.scalars(q))
