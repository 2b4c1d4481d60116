"""A CPU load on the machine for ``carewatch bench dashboard --load N``: N busy processes, and the load average.

The dashboard's budgets are held on a machine doing other work (a care home's
server runs the worker beside the API); ``CpuLoad`` starts ``n`` Python
processes that spin until it stops them, so the bench can put that load on an
otherwise idle machine and say what the load average read while it measured.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass

SPIN = "while True: pass"


@dataclass(frozen=True)
class LoadAverage:
    """The 1, 5 and 15 minute load averages."""

    one: float
    five: float
    fifteen: float

    @classmethod
    def now(cls) -> LoadAverage:
        one, five, fifteen = os.getloadavg()
        return cls(one, five, fifteen)

    def words(self) -> str:
        return f"{self.one:.1f} / {self.five:.1f} / {self.fifteen:.1f}"


class CpuLoad:
    """``with CpuLoad(n):`` — ``n`` busy processes for the block's duration (none for 0)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> CpuLoad:
        for _ in range(self.n):
            self.procs.append(
                subprocess.Popen([sys.executable, "-c", SPIN], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            )
        return self

    def __exit__(self, *exc) -> None:
        for proc in self.procs:
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        self.procs.clear()

    @property
    def running(self) -> int:
        return sum(1 for p in self.procs if p.poll() is None)
