"""``carewatch simulate`` writes the recording, calibration and truth files."""

from __future__ import annotations

import json

import numpy as np

from carewatch.cli import main
from carewatch.sim import simulate


def test_cli_writes_three_files(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "fall", "--seed", "3", "--duration-s", "30", "--out-dir", str(out)]) == 0
    lines = (out / "recording.csv").read_text().splitlines()
    assert lines[0] == "t,a1x,a1y,a1z,a2x,a2y,a2z"
    assert lines[2].split(",")[0] == "0.006173"
    data = np.loadtxt(out / "recording.csv", delimiter=",", skiprows=1)
    sim = simulate("fall", seed=3, duration_s=30)
    np.testing.assert_array_equal(data[:, 1:], sim.recording.samples.reshape(-1, 6))
    np.testing.assert_allclose(data[:, 0], sim.recording.t, atol=5e-7)
    cal = json.loads((out / "calibration.json").read_text())
    assert set(cal) == {"zero_counts", "counts_per_mps2", "misalignment_rad", "separation_m", "sampling_hz", "mount"}
    assert cal["mount"] == "body"
    assert cal == sim.calibration.to_json()
    truth = json.loads((out / "truth.json").read_text())
    assert truth["falls"] == sim.truth.falls and len(truth["speed"]) == len(data)


def test_cli_one_sensor_options(tmp_path):
    out = tmp_path / "one"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "pacing",
                "--duration-s",
                "5",
                "--sensors",
                "1",
                "--gait",
                "smooth",
                "--separation-m",
                "0.08",
                "--out-dir",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "recording.csv").read_text().splitlines()[0] == "t,ax,ay,az"


def test_cli_unknown_scenario_exits_2(tmp_path, capsys):
    assert main(["simulate", "--scenario", "jog", "--out-dir", str(tmp_path)]) == 2
    assert "unknown scenario" in capsys.readouterr().err


def test_cli_imu_board_on_a_belt_with_a_real_trunk(tmp_path):
    out = tmp_path / "belt"
    args = ["simulate", "--scenario", "pacing", "--seed", "2", "--duration-s", "20", "--board", "imu"]
    assert main([*args, "--mount", "body", "--wear", "belt", "--trunk", "--out-dir", str(out)]) == 0
    lines = (out / "recording.csv").read_text().splitlines()
    assert lines[0] == "t,ax,ay,az,gx,gy,gz"
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["mount"] == "body" and cal["sampling_hz"] == 104.0
    data = np.loadtxt(out / "recording.csv", delimiter=",", skiprows=1)
    sim = simulate("pacing", seed=2, duration_s=20, board="imu", mount="body", wear="belt", trunk=True)
    np.testing.assert_allclose(data[:, 4:], sim.recording.gyro_radps, atol=1e-6)
    assert abs(data[:50, 2].mean()) > 0.85 * 9.81  # upright: gravity along the board's y
    slipper = tmp_path / "slipper"  # --board imu alone is still the slipper board
    assert main([*args, "--out-dir", str(slipper)]) == 0
    assert json.loads((slipper / "calibration.json").read_text())["mount"] == "foot"
