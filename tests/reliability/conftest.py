"""Fixtures of the reliability suite (``tests/reliability``, marker ``reliability``).

Fixtures of ``tests/conftest.py`` (``postgres_url``, ``database_url``,
``registered`` …) apply here too.  Everything a test starts is a child
process registered with :class:`Procs`, which SIGKILLs whatever is still
running when the test ends, pass or fail.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
TESTS = HERE.parent
REPO = TESTS.parent


def pytest_collection_modifyitems(config, items):
    # Both ``conftest.py`` files are imported as module ``conftest``; tests elsewhere do
    # ``from conftest import …`` at run time, so leave the top-level one in sys.modules.
    top = str(TESTS / "conftest.py")
    for plugin in config.pluginmanager.get_plugins():
        if getattr(plugin, "__file__", None) == top:
            sys.modules["conftest"] = plugin
            break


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
        proc = subprocess.Popen(args, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True, **kw)
        proc.name = name
        self.procs.append(proc)
        return proc

    @staticmethod
    def kill_group(proc: subprocess.Popen) -> None:
        """SIGKILL the child and everything in its process group."""
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            pass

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
            try:
                fn()
            except Exception:  # noqa: BLE001 - cleanup must go on
                pass
        for proc in self.procs:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # our own child's group (stragglers included)
            except (ProcessLookupError, PermissionError):
                pass
        for proc in self.procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                pass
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
