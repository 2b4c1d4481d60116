"""A gateway on a thread for in-process link tests, and a polling wait."""

from __future__ import annotations

import threading
import time

from carewatch.ingest.gateway import Gateway, GatewayConfig


def wait_for(pred, timeout=120.0, what="condition"):
    """Poll ``pred`` until true; the deadline is generous because a loaded machine is slow, not wrong."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


class ThreadedGateway:
    def __init__(self, port, spool, sink, **kw):
        self.gw = Gateway(
            GatewayConfig(port=str(port), spool_dir=spool, flush_interval_s=0.1, backoff_max_s=0.5, **kw), sink
        )
        self.thread = threading.Thread(target=self.gw.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self.gw

    def __exit__(self, *exc):
        self.gw.stop()
        self.thread.join(30)
