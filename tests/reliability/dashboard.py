"""Dashboard clients of the reliability suite: ``clients`` keep-alive HTTP/1.1 clients (asyncio, own process).

Each client polls like an open dashboard page: the patient list, then the
24-hour speed history (one-minute bins) of the next patient, every
``interval_s``.  Usage: ``python dashboard.py CONFIG.json``; writes
``out`` (JSON: per request time, path kind, status, latency) on SIGTERM or
after ``duration_s``.  A request that fails to connect, times out
(``timeout_s``) or is not 200 is an error.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
import time
from pathlib import Path


async def request(host, port, conn, path, token, timeout_s):
    if conn[0] is None:
        conn[0], conn[1] = await asyncio.wait_for(asyncio.open_connection(host, port), timeout_s)
    reader, writer = conn
    writer.write(
        (
            f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\nAccept: application/json\r\n\r\n"
        ).encode()
    )
    await writer.drain()
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = 0
    for line in head.split(b"\r\n"):
        if line.lower().startswith(b"content-length:"):
            length = int(line.split(b":", 1)[1])
    await reader.readexactly(length)
    return status


async def client(k, cfg, stop, records):
    host, port, token = "127.0.0.1", cfg["port"], cfg["tokens"][k % len(cfg["tokens"])]
    patients = cfg["patients"]
    conn = [None, None]
    i = k
    await asyncio.sleep(k * cfg["interval_s"] / cfg["clients"])  # spread the clients over the interval
    while not stop.is_set():
        start = time.perf_counter()
        for kind, path in (
            ("patients", "/api/v1/patients"),
            ("speed", f"/api/v1/patients/{patients[i % len(patients)]}/speed?resolution_s=60"),
        ):
            t0 = time.perf_counter()
            try:
                status = await asyncio.wait_for(
                    request(host, port, conn, path, token, cfg["timeout_s"]), cfg["timeout_s"]
                )
            except (TimeoutError, OSError, asyncio.IncompleteReadError, ValueError, IndexError) as exc:
                status = f"{type(exc).__name__}"
                if conn[1] is not None:
                    conn[1].close()
                conn[0] = conn[1] = None
            records.append((time.time(), kind, status, time.perf_counter() - t0))
        i += 1
        await asyncio.sleep(max(0.0, cfg["interval_s"] - (time.perf_counter() - start)))
    if conn[1] is not None:
        conn[1].close()


async def main_async(cfg, records):
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    loop.call_later(cfg["duration_s"], stop.set)
    await asyncio.gather(*(client(k, cfg, stop, records) for k in range(cfg["clients"])))


def main(path: str) -> int:
    cfg = json.loads(Path(path).read_text())
    records: list = []
    asyncio.run(main_async(cfg, records))
    tmp = cfg["out"] + ".tmp"
    Path(tmp).write_text(json.dumps(records))
    os.replace(tmp, cfg["out"])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
