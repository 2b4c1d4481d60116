"""``carewatch replay`` (a recording as a board's radio frames) and ``carewatch bench live`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from carewatch.bench.footdata import default_foot_root
from carewatch.bench.live import LiveOptions, laid_end_to_end, run_live_bench
from carewatch.commands.replay import board_stream, radio_bytes, resample_to
from carewatch.errors import InputError
from carewatch.ingest.radio import RadioParser
from carewatch.signal.boards import IMU, PAIR, BoardKind
from carewatch.signal.types import Recording

SHORT_WALK = "vicon_2017-11-22-11-52-02"
"""The shortest real walk (17 s) of ``../shared/data/foot``."""


def _counts_recording(n: int = 500) -> Recording:
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 1024, size=(n, 2, 3)).astype(np.float64)
    return Recording(t=np.arange(n) / 162.0, samples=counts, units="counts", sampling_hz=162.0)


def _imu_recording(fs: float, n: int, noise_mps2: float = 0.1) -> Recording:
    rng = np.random.default_rng(4)
    t = np.arange(n) / fs
    acc = np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), 9.81 + 0 * t]) + rng.normal(
        0, noise_mps2, (n, 3)
    )
    gyro = np.column_stack([0.5 * np.sin(2 * np.pi * 1.5 * t), 0 * t, 0.2 + 0 * t])
    return Recording(t=t, samples=acc[:, None, :], units="mps2", sampling_hz=fs, gyro_radps=gyro)


def test_counts_go_out_as_they_are_and_the_parser_reads_them_back():
    recording = _counts_recording()
    board = board_stream(recording)
    assert board.kind is BoardKind.PAIR and board.sampling_hz == 162.0 and not board.emulated
    np.testing.assert_array_equal(board.counts, recording.samples.reshape(-1, 6))
    raw, lost, corrupted = radio_bytes(board, radio_id=7, seed=1, loss_rate=0.0, corrupt_rate=0.0)
    assert not lost.any() and corrupted == 0
    frames = RadioParser().feed(raw.tobytes(), 0.0, final=True)
    assert len(frames) == len(board.counts)
    np.testing.assert_array_equal(frames.counts, board.counts)
    np.testing.assert_array_equal(frames.kind_code, PAIR.radio_code)
    np.testing.assert_array_equal(frames.seq16, np.arange(len(board.counts)))


def test_loss_and_corruption_drop_whole_frames_only():
    board = board_stream(_counts_recording(4000))
    raw, lost, corrupted = radio_bytes(board, radio_id=7, seed=2, loss_rate=0.02, corrupt_rate=0.005)
    frames = RadioParser().feed(raw[~lost].tobytes(), 0.0, final=True)
    assert 0.01 < lost.mean() < 0.03 and corrupted > 0
    assert len(frames) == len(board.counts) - lost.sum() - corrupted
    np.testing.assert_array_equal(frames.counts, board.counts[frames.seq16])


def test_si_becomes_the_imu_boards_counts_within_a_quantum():
    recording = _imu_recording(IMU.sampling_hz, 1040)  # at the board's own rate: nothing is resampled
    board = board_stream(recording, board=BoardKind.IMU)
    assert board.counts.dtype == np.int16 and board.counts.shape == (1040, 6) and board.clipped_samples == 0
    cal = board.calibration
    acc = (board.counts[:, :3] - cal.zero_counts) / cal.counts_per_mps2
    gyro = board.counts[:, 3:] / IMU.gyro_counts_per_radps
    assert np.abs(acc - recording.samples[:, 0]).max() <= 0.5 / IMU.accel_counts_per_mps2 + 1e-9
    assert np.abs(gyro - recording.gyro_radps).max() <= 0.5 / IMU.gyro_counts_per_radps + 1e-9
    frames = RadioParser().feed(radio_bytes(board, radio_id=1, seed=1, loss_rate=0, corrupt_rate=0)[0].tobytes(), 0.0)
    np.testing.assert_array_equal(frames.counts, board.counts)
    np.testing.assert_array_equal(frames.kind_code, IMU.radio_code)


def test_resampling_to_the_boards_clock_keeps_the_duration_and_the_motion():
    recording = _imu_recording(200.0, 6000, noise_mps2=0.0)  # 30 s
    board = board_stream(recording, board=BoardKind.IMU)
    assert board.sampling_hz == IMU.sampling_hz
    assert abs(board.duration_s - 30.0) <= 1.0 / IMU.sampling_hz
    t = board.t_s
    acc_x = board.counts[:, 0] / IMU.accel_counts_per_mps2
    inner = (t > 1) & (t < 29)
    np.testing.assert_allclose(acc_x[inner], np.sin(2 * np.pi * t[inner]), atol=0.01)
    assert np.abs(board.counts[:, 2] / IMU.accel_counts_per_mps2 - 9.81).max() < 0.01  # no ramp at the ends
    assert len(resample_to(np.zeros((256, 3)), from_hz=256.0, to_hz=104.0)) == 104


def test_a_recording_the_board_cannot_have_made_is_refused():
    with pytest.raises(InputError, match="--board"):
        board_stream(_counts_recording(), board=BoardKind.IMU)
    accel_only = Recording(t=np.arange(300) / 100.0, samples=np.zeros((300, 1, 3)), units="mps2", sampling_hz=100.0)
    with pytest.raises(InputError, match="gyroscope"):
        board_stream(accel_only, board=BoardKind.IMU)


def test_bouts_laid_end_to_end_start_where_the_previous_ended():
    bouts = [
        {"path": {"t": [0.0, 1.0], "x": [5.0, 6.0], "y": [1.0, 1.0]}},
        {"path": None},
        {"path": {"t": [3.0, 4.0], "x": [-2.0, -2.0], "y": [0.0, 2.0]}},
    ]
    t, x, y = laid_end_to_end(bouts)
    np.testing.assert_array_equal(t, [0, 1, 3, 4])
    np.testing.assert_array_equal(x, [0, 1, 1, 1])
    np.testing.assert_array_equal(y, [0, 0, 0, 2])
    assert laid_end_to_end([{"path": None}]) is None


@pytest.mark.slow
def test_bench_live_runs_a_real_walk_through_the_live_path(tmp_path: Path):
    root = default_foot_root()
    if root is None or not (root / f"{SHORT_WALK}.imu.csv.gz").is_file():
        pytest.skip("../shared/data/foot is missing")
    # A 30 s window without context keeps the test short; the 17 s walk lies inside one window (the bench
    # starts it there), so the worker reads exactly its frames with the production pipeline.
    options = LiveOptions(board=BoardKind.IMU, mount="foot", loss_rate=0.02, window_s=30.0, context_s=0.0)
    report = run_live_bench([root / f"{SHORT_WALK}.imu.csv.gz"], out_dir=tmp_path, options=options)
    (row,) = report["recordings"]
    assert row["error"] is None
    doc = json.loads((tmp_path / f"{SHORT_WALK}.json").read_text())
    assert set(doc) >= {"t", "speed", "x", "y", "bouts", "events", "pattern"}
    assert len(doc["t"]) == len(doc["speed"]) == len(doc["x"]) == len(doc["y"]) > 10
    assert doc["bouts"] and all(b["path"] is not None for b in doc["bouts"])
    assert doc["events"] == []  # no fall in a walk
    live, offline = row["live"], row["offline"]
    assert live["bouts"] >= 1 and live["falls"] == 0
    assert abs(live["distance_m"] - offline["distance_m"]) <= 0.1 * offline["distance_m"]
    assert 0.8 <= live["distance_ratio"] <= 1.2  # against the VICON reference
    assert row["radio"]["lost"] > 0 and row["stored_frames"] == row["radio"]["frames"] - row["radio"]["lost"]
