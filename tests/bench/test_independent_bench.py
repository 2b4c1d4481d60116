"""``carewatch bench independent`` on a few of the independent simulator's recordings."""

import gzip
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from carewatch.bench.independent import (
    CAL_SUFFIX,
    CSV_SUFFIX,
    TRUTH_SUFFIX,
    default_independent_root,
    find_recordings,
    run_independent_bench,
    score_recording,
)

ROOT = default_independent_root()
CHOSEN = ("direct-gait-9001", "direct-gait-fall-9008", "lapping-gait-9005")
pytestmark = pytest.mark.skipif(
    ROOT is None or not all(name in find_recordings(ROOT) for name in CHOSEN),
    reason="no ../shared/data/sim-independent",
)


def _link(directory, name, *, truth=None):
    for suffix in (CSV_SUFFIX, CAL_SUFFIX) + (() if truth is not None else (TRUTH_SUFFIX,)):
        (directory / f"{name}{suffix}").symlink_to(ROOT / f"{name}{suffix}")
    if truth is not None:
        with gzip.open(directory / f"{name}{TRUTH_SUFFIX}", "wt", encoding="utf-8") as stream:
            json.dump(truth, stream)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    directory = tmp_path_factory.mktemp("independent")
    for name in CHOSEN:
        _link(directory, name)
    return run_independent_bench(directory, own_seeds=0, progress=lambda message: None)


def test_the_figures_are_finite_and_sane(report):
    rows = {r["name"]: r for r in report["independent_recordings"]}
    assert sorted(rows) == sorted(CHOSEN)
    for row in rows.values():
        assert 0.0 <= row["whole_disparity"] <= 1.0
        assert all(0.0 <= d <= 1.0 for d in row["bout_disparities"]) and row["bout_disparities"]
        assert 0.0 <= row["speed_rmse_mps"] < 0.5
        assert 0.0 <= row["bout_speed_error"] < 1.0
        assert row["pattern_hit"] is not None and row["true_pattern"] is not None
        assert 0 <= row["falls_found"] <= row["falls_total"]
    assert rows["direct-gait-fall-9008"]["falls_total"] == 1
    summary = report["independent"]
    assert summary["recordings"] == len(CHOSEN) and summary["falls_total"] == 1
    for key in ("whole_disparity_mean", "bout_disparity_mean", "speed_rmse_mean_mps", "bout_speed_error_mean"):
        assert math.isfinite(summary[key])
    assert "**mean of 3**" in report["markdown"] and "own simulator" not in report["markdown"]


def test_a_shuffled_truth_path_scores_worse(report, tmp_path):
    name = "lapping-gait-9005"
    with gzip.open(ROOT / f"{name}{TRUTH_SUFFIX}", "rt", encoding="utf-8") as stream:
        truth = json.load(stream)
    order = np.random.default_rng(1).permutation(len(truth["x"]))
    truth["x"] = np.asarray(truth["x"])[order].tolist()
    truth["y"] = np.asarray(truth["y"])[order].tolist()
    _link(tmp_path, name, truth=truth)
    good = next(r for r in report["independent_recordings"] if r["name"] == name)
    shuffled = score_recording(tmp_path, name)
    assert shuffled.whole_disparity > good["whole_disparity"] + 0.3


def test_the_cli_names_data_on_an_empty_directory(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "carewatch", "bench", "independent", "--data", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0
    assert "--data" in done.stderr and "no recordings" in done.stderr
