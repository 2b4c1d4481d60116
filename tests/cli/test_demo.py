"""The README's main job, ``carewatch demo``, really started: boards → ptys → gateways → worker → API → webhooks."""

import re
import signal
import sqlite3
import subprocess
import sys
import time

import httpx
import pytest

from carewatch.bench.net import free_port

pytestmark = pytest.mark.slow


def run_demo(data_dir, port, hook_port, mail_port, seconds):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "carewatch",
            "demo",
            "--data-dir",
            str(data_dir),
            "--port",
            str(port),
            "--webhook-port",
            str(hook_port),
            "--mail-port",
            str(mail_port),
            "--seconds",
            str(seconds),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_demo_streams_analyses_alerts_and_keeps_data(tmp_path):
    port, hook_port, mail_port = free_port(), free_port(), free_port()
    demo = run_demo(tmp_path, port, hook_port, mail_port, seconds=600)
    lines, deadline = [], time.monotonic() + 240
    password, fall_seen, mail_seen, token = None, False, False, None
    try:
        while time.monotonic() < deadline and not (fall_seen and mail_seen and token):
            line = demo.stdout.readline()
            if not line:
                break
            lines.append(line)
            if m := re.match(r"\s+nurse\s+password (\S+)", line):
                password = m.group(1)
            fall_seen |= "alert.created fall critical" in line
            # the relative's e-mail, through Apprise to the demo's SMTP sink, in words
            mail_seen |= (
                "[e-mail to daughter@example.org]" in line and "possible fall" in line and "Bert Bloggs, room 2" in line
            )
            if password and token is None and "Ctrl-C" in line:
                reply = httpx.post(
                    f"http://127.0.0.1:{port}/api/v1/auth/token",
                    json={"username": "nurse", "password": password},
                    timeout=10,
                )
                assert reply.status_code == 200, reply.text
                token = reply.json()["access_token"]
        assert fall_seen and mail_seen, "".join(lines)
        patients = httpx.get(
            f"http://127.0.0.1:{port}/api/v1/patients", headers={"Authorization": f"Bearer {token}"}, timeout=10
        ).json()
        names = {p["display_name"] for p in (patients["items"] if isinstance(patients, dict) else patients)}
        assert {"Ada Lovelace", "Bert Bloggs", "Clara Oswald", "Dora Marquez"} <= names
        dashboard = httpx.get(f"http://127.0.0.1:{port}/", timeout=10)
        assert dashboard.status_code == 200
    finally:
        demo.send_signal(signal.SIGINT)  # what Ctrl-C does
        out, _ = demo.communicate(timeout=60)
        lines.append(out)
    assert demo.returncode == 0, "".join(lines)
    assert "demo stopped" in "".join(lines)
    db = sqlite3.connect(tmp_path / "carewatch.sqlite")
    frames_before = db.execute("select sum(end_seq - start_seq) from frame_chunks").fetchone()[0]
    alerts_before = db.execute("select count(*) from alerts where kind = 'fall'").fetchone()[0]
    db.close()
    assert frames_before > 4 * 162 * 10 and alerts_before >= 1

    again = run_demo(tmp_path, port, hook_port, mail_port, seconds=15)
    out, _ = again.communicate(timeout=180)
    assert again.returncode == 0, out
    db = sqlite3.connect(tmp_path / "carewatch.sqlite")
    assert db.execute("select count(*) from patients").fetchone()[0] == 4
    assert db.execute("select sum(end_seq - start_seq) from frame_chunks").fetchone()[0] >= frames_before
    assert db.execute("select count(*) from alerts where kind = 'fall'").fetchone()[0] >= alerts_before
    assert db.execute("pragma integrity_check").fetchone()[0] == "ok"
