"""``carewatch bench trunk`` on real lower-back walks: the IMU board's turn and shape, the emulated pair's board."""

import subprocess
import sys

import numpy as np
import pytest

from carewatch.bench.trunk import aggregate, back_axes, board_input, default_uturn_root, load_trunk_trials, score
from carewatch.signal.pipeline import Pipeline

UTURN = default_uturn_root()
pytestmark = pytest.mark.skipif(UTURN is None or not (UTURN / "index.json").is_file(), reason="no ../shared/data/uturn")


@pytest.fixture(scope="module")
def trials():
    every = load_trunk_trials(UTURN)
    return [trial for trial in every if trial.subject in (1, 6)]


def _figures(trials, board):
    rows = []
    for k, trial in enumerate(trials):
        recording, calibration = board_input(trial, board, seed=k)
        rows.append(score(trial, board, Pipeline().run(recording, calibration)))
    return aggregate(rows)


def test_the_imu_board_at_the_belt_sees_the_u_turn_and_the_shape(trials):
    figures = _figures(trials, "imu")
    assert figures["trials"] >= 10
    assert figures["heading_within_30_deg"] >= 0.9
    assert figures["disparity_median"] <= 0.05
    assert 0.9 <= figures["distance_ratio_median"] <= 1.15 and figures["within_20_percent"] >= 0.8


def test_the_emulated_pair_lies_across_the_back(trials):
    trial = trials[0]
    axes = back_axes(trial)
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-9)
    up = trial.acc_mps2[trial.t < trial.walk_s[0] - 0.5].mean(axis=0)
    assert abs(axes[0] @ up) / np.linalg.norm(up) < 0.05  # the pair is horizontal
    recording, calibration = board_input(trial, "pair", seed=1)
    assert recording.samples.shape[1] == 2 and recording.gyro_radps is None
    assert calibration.mount == "body"


def test_the_cli_names_missing_data(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "carewatch", "bench", "trunk", "--data", str(tmp_path)], capture_output=True, text=True
    )
    assert done.returncode != 0
    assert "--data" in done.stderr and "uturn recordings not found" in done.stderr
