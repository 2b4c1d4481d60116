"""Where a gateway delivers its blocks: straight into a database, or to a CareWatch server over HTTP."""

from __future__ import annotations

import logging
from typing import Protocol

import httpx

from carewatch.ingest import batch
from carewatch.ingest.batch import Block
from carewatch.ingest.service import MAX_AGE_S, MAX_FUTURE_S, IngestReport, ingest_blocks
from carewatch.store.db import Database

log = logging.getLogger(__name__)
MAX_REQUEST_FRAMES = 262_144
RETRY_STATUS = {401, 403, 408, 429}


class SinkUnavailable(RuntimeError):
    """Delivery failed for now; the gateway keeps the frames and retries."""


class Sink(Protocol):
    def send(self, blocks: list[Block]) -> IngestReport: ...

    def close(self) -> None: ...


class DatabaseSink:
    """Writes blocks into the database at ``url`` (one transaction per batch)."""

    def __init__(
        self, url: str, *, chunk_frames: int = 1024, max_future_s: float = MAX_FUTURE_S, max_age_s: float = MAX_AGE_S
    ) -> None:
        self.db = Database(url)
        self.chunk_frames = chunk_frames
        self.max_future_s, self.max_age_s = max_future_s, max_age_s

    def send(self, blocks: list[Block]) -> IngestReport:
        try:
            with self.db.write() as session:
                return ingest_blocks(
                    session,
                    blocks,
                    chunk_frames=self.chunk_frames,
                    max_future_s=self.max_future_s,
                    max_age_s=self.max_age_s,
                )
        except Exception as exc:  # the database is down or busy: keep the frames
            raise SinkUnavailable(f"database: {exc}") from exc

    def close(self) -> None:
        self.db.dispose()


class HttpSink:
    """POSTs binary batches to ``{server}/api/v1/ingest`` with an API key."""

    def __init__(self, server: str, key: str, *, timeout_s: float = 30.0) -> None:
        self.url = server.rstrip("/") + "/api/v1/ingest"
        self.client = httpx.Client(
            timeout=timeout_s, headers={"authorization": f"Bearer {key}", "content-type": batch.MEDIA_TYPE}
        )

    def send(self, blocks: list[Block]) -> IngestReport:
        report = IngestReport()
        for part in _requests(blocks):
            try:
                r = self.client.post(self.url, content=batch.encode_binary(part))
            except httpx.HTTPError as exc:
                raise SinkUnavailable(f"server: {exc}") from exc
            if r.status_code >= 500 or r.status_code in RETRY_STATUS:
                raise SinkUnavailable(f"server answered {r.status_code}: {r.text[:200]}")
            if r.status_code >= 400:  # the server cannot use this batch at all; retrying would block the spool
                log.error(
                    "server refused a batch of %d frames: %s %s",
                    sum(len(b.counts) for b in part),
                    r.status_code,
                    r.text[:200],
                )
                report.rejected += sum(len(b.counts) for b in part)
                report.reasons[f"http_{r.status_code}"] += sum(len(b.counts) for b in part)
                continue
            body = r.json()
            report.stored += body["stored"]
            report.duplicate += body["duplicate"]
            report.rejected += body["rejected"]
            report.reasons.update(body["reasons"])
        return report

    def close(self) -> None:
        self.client.close()


def _requests(blocks: list[Block]) -> list[list[Block]]:
    """Split blocks into requests of at most :data:`MAX_REQUEST_FRAMES` frames."""
    parts: list[list[Block]] = [[]]
    size = 0
    for b in blocks:
        n = len(b.counts)
        if parts[-1] and (size + n > MAX_REQUEST_FRAMES or len(parts[-1]) >= batch.MAX_BLOCKS):
            parts.append([])
            size = 0
        parts[-1].append(b)
        size += n
    return parts
