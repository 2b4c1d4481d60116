"""Fixtures of the reliability suite (``tests/reliability``, marker ``reliability``).

Fixtures of ``tests/conftest.py`` (``postgres_url``, ``database_url``,
``registered`` …) apply here too.  Everything a test starts is a child
process registered with :class:`Procs`, which SIGKILLs whatever is still
running when the test ends, pass or fail.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent
REPO = TESTS.parent


class Procs:
    """Child processes of one test; :meth:`cleanup` kills every one still alive (by pid)."""

    def __init__(self, logdir: Path) -> None:
        self.logdir = logdir
        self.procs: list[subprocess.Popen] = []
        self.logs = []
        self.finalizers = []  # callables run at cleanup (receivers and other in-process servers)

    def start(self, name: str, args: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        log = open(self.logdir / f"{name}.log", "ab")
        self.logs.append(log)
        # each child leads its own process group, so the API's uvicorn workers die with it
        proc = subprocess.Popen(
            args,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            **kw,
        )
        proc.name = name
        self.procs.append(proc)
        return proc

    @staticmethod
    def kill_group(proc: subprocess.Popen) -> None:
        """SIGKILL the child and everything in its process group."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)

    @staticmethod
    def stop(proc: subprocess.Popen, timeout_s: float = 15.0) -> int | None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        return proc.returncode

    def cleanup(self) -> None:
        for fn in self.finalizers:
            with contextlib.suppress(Exception):
                fn()
        for proc in self.procs:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)  # our own child's group (stragglers included)
        for proc in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(10)
        for log in self.logs:
            log.close()

    def tail(self, name: str, n: int = 2000) -> str:
        path = self.logdir / f"{name}.log"
        return path.read_text(errors="replace")[-n:] if path.exists() else ""


@pytest.fixture
def procs(tmp_path):
    p = Procs(tmp_path)
    yield p
    p.cleanup()
