"""Store decoded batch blocks: validation per block, one idempotent write per board."""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone

import numpy as np
from sqlalchemy.orm import Session

from carewatch.ingest.batch import Block
from carewatch.store import queries

MAX_FUTURE = timedelta(days=1)
EARLIEST = datetime(2000, 1, 1, tzinfo=timezone.utc)


@dataclass
class IngestReport:
    """What happened to the frames of a batch; ``rejected`` reasons count frames."""

    stored: int = 0
    duplicate: int = 0
    rejected: int = 0
    reasons: Counter = field(default_factory=Counter)
    blocks: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "stored": self.stored,
            "duplicate": self.duplicate,
            "rejected": self.rejected,
            "reasons": dict(self.reasons),
            "blocks": self.blocks,
        }


def _block_problem(block: Block, device, allowed_device_id: int | None, now: datetime) -> str | None:
    if device is None:
        return "unknown_device"
    if allowed_device_id is not None and device.id != allowed_device_id:
        return "device_not_allowed"
    if len(block.counts) and block.counts.shape[1] != 3 * device.n_sensors:
        return "channel_count_mismatch"
    if len(block.counts) and (block.counts.min() < 0 or block.counts.max() > 1023):
        return "counts_out_of_range"
    if not EARLIEST <= block.start_at <= now + MAX_FUTURE:
        return "time_out_of_range"
    return None


def ingest_blocks(
    session: Session, blocks: list[Block], *, allowed_device_id: int | None = None, chunk_frames: int = 1024
) -> IngestReport:
    """Store ``blocks`` (within the caller's transaction) and report per block.

    ``allowed_device_id`` restricts a device key to its own board; gateway
    keys pass None.
    """
    report = IngestReport()
    devices = queries.devices_by_radio_id(session, (b.radio_id for b in blocks))
    now = datetime.now(timezone.utc)
    per_device: dict[int, list[tuple[int, Block]]] = defaultdict(list)
    results: list[dict] = [{} for _ in blocks]
    rejected: Counter = Counter()
    for i, block in enumerate(blocks):
        device = devices.get(block.radio_id)
        problem = _block_problem(block, device, allowed_device_id, now)
        n = len(block.counts)
        results[i] = {"radio_id": block.radio_id, "start_seq": block.start_seq, "frames": n}
        if problem is not None:
            results[i].update(stored=0, duplicate=0, rejected=n, reason=problem)
            report.rejected += n
            report.reasons[problem] += n
            if device is not None and problem != "device_not_allowed":
                rejected[device.id] += n
            continue
        per_device[device.id].append((i, block))
    runs = {
        device_id: [queries.FrameRun(b.start_seq, b.start_at, np.asarray(b.counts)) for _, b in items]
        for device_id, items in per_device.items()
    }
    outcomes = queries.ingest_runs(session, runs, chunk_frames=chunk_frames) if runs else {}
    for device_id in sorted(set(per_device) | set(rejected)):
        crc_errors = 0
        for (i, block), out in zip(per_device.get(device_id, []), outcomes.get(device_id, [])):
            results[i].update(stored=out.stored, duplicate=out.duplicate, rejected=0)
            report.stored += out.stored
            report.duplicate += out.duplicate
            if out.stored or not len(block.counts):  # a resent block does not count its errors again
                crc_errors += block.link_errors
        queries.add_ingest_errors(session, device_id, crc_errors=crc_errors, rejected=rejected[device_id])
    report.blocks = results
    return report
