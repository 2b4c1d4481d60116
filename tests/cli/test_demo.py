"""The README's main job, ``carewatch demo``, really started: boards → ptys → gateways → worker → API → webhooks."""

import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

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


TRUE_PATTERN = {"Ada Lovelace": "pacing", "Clara Oswald": "lapping"}
"""The residents in IMU slippers, and the travel pattern each is simulated with."""


def assert_the_demo_tells_the_truth(port, token, patients, timeout_s=240.0):
    """What reaches the nurse is what the boards measured: the IMU slippers' patterns at walking speeds, the pair in
    clothing with shapes from the trunk, the pair in a slipper with bouts but no path and no pattern, and why."""
    headers = {"Authorization": f"Bearer {token}"}
    api = f"http://127.0.0.1:{port}/api/v1/patients"
    deadline = time.monotonic() + timeout_s
    while True:
        bouts = {
            name: httpx.get(f"{api}/{p['id']}/bouts", headers=headers, timeout=10).json()
            for name, p in patients.items()
        }
        bouts = {name: b["bouts"] for name, b in bouts.items()}
        if all(len(bouts[name]) >= 2 for name in ("Ada Lovelace", "Clara Oswald", "Dora Marquez")):
            break
        assert time.monotonic() < deadline, f"bouts so far: { {n: len(b) for n, b in bouts.items()} }"
        time.sleep(5)
    for name, pattern in TRUE_PATTERN.items():
        shown = bouts[name]
        assert all(b["heading_source"] == "gyro" and b["trajectory"] for b in shown), name
        assert sum(b["pattern"] == pattern for b in shown) >= 0.75 * len(shown), (name, [b["pattern"] for b in shown])
        speeds = sorted(b["mean_speed_mps"] for b in shown)
        assert 0.35 <= speeds[len(speeds) // 2] <= 1.2, (name, speeds)
    slipper_pair = bouts["Dora Marquez"]
    assert all(b["trajectory"] is None and b["pattern"] is None for b in slipper_pair)
    assert all(b["heading_source"] == "none" for b in slipper_pair)
    assert 0.35 <= sorted(b["mean_speed_mps"] for b in slipper_pair)[len(slipper_pair) // 2] <= 1.2
    boards = {name: p["status"]["boards"] for name, p in patients.items()}
    assert boards["Dora Marquez"][0]["heading_source"] == "none"
    assert "IMU slipper board" in boards["Dora Marquez"][0]["measures"]
    assert boards["Bert Bloggs"][0] | {"measures": ""} == {
        "serial_number": "DEMO-102",
        "kind": "pair",
        "mount": "body",
        "heading_source": "pair",
        "measures": "",
    }
    devices = httpx.get(f"http://127.0.0.1:{port}/api/v1/devices", headers=headers, timeout=10).json()
    assert all(d["mount_warning"] is None for d in devices), [d["mount_warning"] for d in devices]


def test_demo_streams_analyses_alerts_and_keeps_data(tmp_path):
    port, hook_port, mail_port = free_port(), free_port(), free_port()
    demo = run_demo(tmp_path, port, hook_port, mail_port, seconds=600)
    lines, deadline = [], time.monotonic() + 240
    password, fall_seen, mail_seen, stop_link_seen, token = None, False, False, False, None
    try:
        while time.monotonic() < deadline and not (fall_seen and mail_seen and stop_link_seen and token):
            line = demo.stdout.readline()
            if not line:
                break
            lines.append(line)
            if m := re.match(r"\s+nurse\s+password (\S+)", line):
                password = m.group(1)
            fall_seen |= "alert.created fall critical" in line
            # the relative's e-mail, through the mail relay of the settings (the demo's SMTP sink), in words
            mail_seen |= (
                "[e-mail to daughter@example.org]" in line and "possible fall" in line and "Bert Bloggs, room 2" in line
            )
            stop_link_seen |= "Stop them: http://" in line and "/api/v1/email/unsubscribe?token=" in line
            if password and token is None and "Ctrl-C" in line:
                reply = httpx.post(
                    f"http://127.0.0.1:{port}/api/v1/auth/token",
                    json={"username": "nurse", "password": password},
                    timeout=10,
                )
                assert reply.status_code == 200, reply.text
                token = reply.json()["access_token"]
        assert fall_seen and mail_seen and stop_link_seen, "".join(lines)
        # a second start on the same data directory says that a demo runs there, and changes nothing
        second = run_demo(tmp_path, free_port(), free_port(), free_port(), seconds=5)
        out, _ = second.communicate(timeout=120)
        assert second.returncode == 2, out
        assert "a demo is already running with the data directory" in out and f":{port}/" in out, out
        assert "password " not in out and "Traceback" not in out, out
        reply = httpx.post(
            f"http://127.0.0.1:{port}/api/v1/auth/token", json={"username": "nurse", "password": password}, timeout=10
        )
        assert reply.status_code == 200, "the running demo's password must still be the one it printed"
        patients = httpx.get(
            f"http://127.0.0.1:{port}/api/v1/patients", headers={"Authorization": f"Bearer {token}"}, timeout=10
        ).json()
        listed = patients["items"] if isinstance(patients, dict) else patients
        names = {p["display_name"] for p in listed}
        assert {"Ada Lovelace", "Bert Bloggs", "Clara Oswald", "Dora Marquez"} <= names
        assert_the_demo_tells_the_truth(port, token, {p["display_name"]: p for p in listed})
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


@pytest.mark.parametrize(
    ("option", "what"),
    [("--port", "the dashboard and API"), ("--mail-port", "the mail sink"), ("--webhook-port", "webhook listener 1")],
)
def test_a_taken_port_is_named_with_the_option_that_moves_it(tmp_path, option, what):
    ports = {"--port": free_port(), "--mail-port": free_port(), "--webhook-port": free_port()}
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", ports[option]))
        taken.listen()
        demo = run_demo(tmp_path, ports["--port"], ports["--webhook-port"], ports["--mail-port"], seconds=5)
        out, _ = demo.communicate(timeout=120)
    assert demo.returncode == 2, out
    [line] = out.strip().splitlines()  # one line, no traceback
    assert line.startswith(f"carewatch demo: error: port {ports[option]} ({what}") and "in use" in line, line
    assert f"another port with {option} N" in line and f"./scripts/demo.sh passes {option} on" in line, line
    assert not (tmp_path / "carewatch.sqlite").exists()  # nothing was set up: no new passwords


ROOT = Path(__file__).resolve().parents[2]
FAKE_PYTHON = """#!/usr/bin/env bash
# Stands in for python3 in a copy of the repository: makes the venv, records pip, runs anything else for real.
if [ "$1 $2" = "-m venv" ]; then mkdir -p "$3/bin"; cp "$0" "$3/bin/python"; exit 0; fi
if [ "$1 $2" = "-m pip" ]; then
    echo "pip $*" >> pip.log
    printf '#!/usr/bin/env bash\necho "carewatch $*"\n' > .venv/bin/carewatch; chmod +x .venv/bin/carewatch
    exit 0
fi
exec {python} "$@"
"""


def test_demo_sh_says_what_the_first_run_installs_and_passes_the_options_on(tmp_path):
    """scripts/demo.sh and setup.sh themselves, in a copy of the repository whose python records the install."""
    (tmp_path / "scripts").mkdir()
    for script in ("demo.sh", "setup.sh"):
        (tmp_path / "scripts" / script).write_text((ROOT / "scripts" / script).read_text())
    (tmp_path / "scripts" / "node-tools.sh").write_text("#!/usr/bin/env bash\n")
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    fake = tmp_path / "python3"
    fake.write_text(FAKE_PYTHON.format(python=sys.executable))
    for script in [fake, *(tmp_path / "scripts").iterdir()]:
        script.chmod(0o755)
    env = {**os.environ, "PYTHON": str(fake)}
    first = subprocess.run(
        [str(tmp_path / "scripts" / "demo.sh"), "--port", "8100", "--mail-port", "8125", "--webhook-port", "8865"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert first.returncode == 0, first.stderr
    said = first.stdout.splitlines()
    assert "first run" in said[0] and "about 1–2 minutes" in said[0], said
    pinned = len(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"])
    assert "numpy" in said[0] and "fastapi" in said[0] and f"with its {pinned} pinned packages" in said[0], said
    assert said[-1] == "carewatch demo --data-dir demo-data --port 8100 --mail-port 8125 --webhook-port 8865", said
    assert (tmp_path / "pip.log").read_text().count("install") == 1
    again = subprocess.run(
        [str(tmp_path / "scripts" / "demo.sh")], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
    )
    assert "first run" not in again.stdout and again.stdout.splitlines()[-1] == "carewatch demo --data-dir demo-data"
