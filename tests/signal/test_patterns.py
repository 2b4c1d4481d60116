"""Travel-pattern classifier on synthetic paths and simulator truth."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from carewatch.signal.patterns import (
    RECORDING_CALIBRATION,
    calibrated,
    classify_path,
    classify_recording,
    recording_pattern,
    recording_raw_pattern,
)
from carewatch.signal.results import Bout, BoutPath, PatternSummary
from carewatch.sim import simulate

FS_HZ = 20.0


def _polyline(corners, speed_mps=0.8, pause_s=1.5):
    """Walk through corner points at constant speed, pausing at each corner."""
    pts, t_now, ts = [np.asarray(corners[0], float)], 0.0, [0.0]
    for a, b in itertools.pairwise(corners):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.linalg.norm(b - a) / speed_mps * FS_HZ))
        for k in range(1, n + 1):
            pts.append(a + (b - a) * k / n)
            ts.append(t_now + k / FS_HZ)
        t_now = ts[-1]
        for k in range(1, int(pause_s * FS_HZ)):  # turn on the spot: path stops
            pts.append(b.copy())
            ts.append(t_now + k / FS_HZ)
        t_now = ts[-1]
    p = np.array(pts)
    return np.array(ts), p[:, 0], p[:, 1]


def _circle(radius_m, laps, speed_mps=0.7):
    t = np.arange(0.0, 2 * np.pi * radius_m * laps / speed_mps, 1 / FS_HZ)
    phase = speed_mps * t / radius_m
    return t, radius_m * np.cos(phase), radius_m * np.sin(phase)


def _perturb(t, x, y, rng):
    """Scale ±30 %, rotate, translate, shear, drift and jitter an estimated path."""
    scale, angle, shear = rng.uniform(0.7, 1.3), rng.uniform(0, 2 * np.pi), rng.uniform(-0.1, 0.1)
    xs = x + shear * y
    c, s = np.cos(angle), np.sin(angle)
    drift = rng.normal(0.0, 0.02, 2)
    xp = scale * (c * xs - s * y) + drift[0] * (t - t[0]) + rng.normal(0, 0.03, len(t)) + 4.0
    yp = scale * (s * xs + c * y) + drift[1] * (t - t[0]) + rng.normal(0, 0.03, len(t)) - 2.0
    return xp, yp


SYNTHETIC = {
    "direct": lambda: _polyline([(0, 0), (6, 0.5), (9, 2.0)]),
    "pacing": lambda: _polyline([(0, 0), (3, 0), (0, 0.1), (3, 0.1), (0, 0.0)]),
    "lapping": lambda: _circle(1.5, 3.0),
    "random": lambda: _polyline([(0, 0), (3, 1), (2, 4), (-1, 3), (0, 1), (-2, -1), (1, -2)]),
    "none": lambda: _polyline([(0, 0), (0.4, 0.1)]),
}


@pytest.mark.parametrize("label", list(SYNTHETIC))
def test_synthetic_paths(label):
    t, x, y = SYNTHETIC[label]()
    got, confidence = classify_path(t, x, y)
    assert got == label
    assert 0.0 <= confidence <= 1.0


@pytest.mark.parametrize("label", ["direct", "pacing", "lapping", "random"])
def test_invariant_to_similarity_transforms(label):
    t, x, y = SYNTHETIC[label]()
    for scale, angle in ((0.7, 1.0), (1.3, -2.5)):
        c, s = np.cos(angle), np.sin(angle)
        xs, ys = scale * (c * x - s * y) + 10.0, scale * (s * x + c * y) - 7.0
        assert classify_path(t, xs, ys)[0] == label


def _truth_bout_paths(scenarios, seeds, gait="steps"):
    for scenario in scenarios:
        for seed in seeds:
            truth = simulate(scenario, seed=seed, gait=gait).truth
            for bout in truth.bouts:
                m = (truth.t >= bout["start"]) & (truth.t < bout["end"])
                yield bout["pattern"], truth.t[m], truth.x[m], truth.y[m], seed


TRAVEL = ("direct", "pacing", "lapping", "random", "fall", "sit", "lie")


@pytest.mark.parametrize("gait", ["steps", "smooth"])
def test_truth_paths_of_every_scenario(gait):
    results = [(label, classify_path(t, x, y)[0]) for label, t, x, y, _ in _truth_bout_paths(TRAVEL, range(12), gait)]
    labels = {label for label, _ in results}
    assert {"direct", "pacing", "lapping", "random", "none"} <= labels
    accuracy = np.mean([a == b for a, b in results])
    assert accuracy >= 0.95
    for label in labels:  # every class, not just the frequent ones
        per_class = [a == b for a, b in results if a == label]
        assert np.mean(per_class) >= 0.9, label


def _heading_drift(t, x, y, rng):
    """Rotate the velocity by a slowly growing heading error (~1 °/s) and re-integrate."""
    vx, vy = np.gradient(x, t), np.gradient(y, t)
    error = np.deg2rad(rng.normal(0.0, 1.0)) * (t - t[0])
    dt = np.gradient(t)
    c, s = np.cos(error), np.sin(error)
    return np.cumsum((c * vx - s * vy) * dt), np.cumsum((s * vx + c * vy) * dt)


def test_heading_drift_distorted_truth_paths():
    rng = np.random.default_rng(8)
    results = [
        classify_path(t, *_heading_drift(t, x, y, rng))[0] == label
        for label, t, x, y, _ in _truth_bout_paths(("direct", "pacing", "lapping", "random"), range(24, 36))
    ]
    assert np.mean(results) >= 0.95


def test_perturbed_truth_paths():
    rng = np.random.default_rng(7)
    results = []
    for label, t, x, y, _ in _truth_bout_paths(("direct", "pacing", "lapping", "random"), range(12, 24)):
        xp, yp = _perturb(t, x, y, rng)
        results.append(classify_path(t, xp, yp)[0] == label)
    assert np.mean(results) >= 0.95


def test_direct_with_short_hook_at_the_end():
    t, x, y = _polyline([(0, 0), (6, 0), (5.4, 0.05)])
    assert classify_path(t, x, y)[0] == "direct"


def test_short_paths_are_none_and_nan_tolerated():
    t = np.linspace(0, 5, 100)
    assert classify_path(t, 0.1 * t, 0 * t)[0] == "none"
    assert classify_path(t[:1], t[:1], t[:1])[0] == "none"
    x = 1.5 * t
    x[10] = np.nan
    assert classify_path(t, x, 0 * t)[0] == "direct"


def test_classify_recording_is_duration_weighted():
    bouts = [
        {"start": 0, "end": 10, "pattern": "direct", "confidence": 0.9},
        {"start": 20, "end": 60, "pattern": "pacing", "confidence": 0.8},
        {"start": 70, "end": 75, "pattern": "direct"},
        {"start": 80, "end": 200, "pattern": "none", "confidence": 1.0},
    ]
    label, confidence = classify_recording(bouts)
    assert label == "pacing"
    assert confidence == pytest.approx(40 / 55 * 0.8)
    assert classify_recording([]) == ("none", 1.0)
    assert classify_recording([{"start": 0, "end": 2, "pattern": "none", "confidence": 0.7}]) == (
        "none",
        pytest.approx(0.7),
    )


def test_recording_pattern_of_bouts_matches_the_dict_form():
    spans = [(0, 10, "direct", 0.9), (20, 60, "pacing", 0.8), (70, 75, "direct", 1.0), (80, 200, "none", 1.0)]
    path = BoutPath(t_s=(0.0,), x_m=(0.0,), y_m=(0.0,))
    bouts = [Bout(float(a), float(b), 1.0, float(b - a), path, p, c) for a, b, p, c in spans]
    summary = recording_pattern(bouts)
    dicts = [{"start": a, "end": b, "pattern": p, "confidence": c} for a, b, p, c in spans]
    label, raw = classify_recording(dicts)
    assert (label, raw) == recording_raw_pattern(bouts) == ("pacing", pytest.approx(40 / 55 * 0.8))
    # the confidence shown is the corpus accuracy of recording labels given with that raw score, by boards
    # whose heading comes from the same source (a Bout's default: the pair)
    pair = calibrated("pacing", raw, RECORDING_CALIBRATION, heading_source="pair")
    assert summary == PatternSummary("pacing", pair, heading_source="pair")
    assert pair != calibrated("pacing", raw, RECORDING_CALIBRATION, heading_source="gyro")
    assert summary.as_dict() == {
        "label": "pacing",
        "confidence": summary.confidence,
        "heading_source": "pair",
        "reason": None,
    }
    assert recording_pattern([]) == PatternSummary("none", 1.0)


def _ellipse(radius_m, laps, ratio, speed_mps=0.7):
    t = np.arange(0.0, 2 * np.pi * radius_m * laps / speed_mps, 1 / FS_HZ)
    phase = speed_mps * t / radius_m
    return t, radius_m * np.sqrt(ratio) * np.cos(phase), radius_m / np.sqrt(ratio) * np.sin(phase)


@pytest.mark.parametrize("laps", [1.0, 1.2, 2.0, 3.0])
@pytest.mark.parametrize("ratio", [1.0, 1.3])
def test_single_and_elliptic_laps_are_lapping(laps, ratio):
    """One circle round a table is lapping too (the old threshold of 1.5 laps called it random)."""
    t, x, y = _ellipse(1.2, laps, ratio)
    assert classify_path(t, x, y)[0] == "lapping"


def test_a_half_circle_is_not_lapping():
    t, x, y = _ellipse(1.5, 0.5, 1.0)
    assert classify_path(t, x, y)[0] != "lapping"


def test_truth_paths_of_the_hard_variant():
    results = []
    for scenario in ("direct", "pacing", "lapping", "random"):
        for seed in range(8):
            truth = simulate(scenario, seed=seed, variant="hard").truth
            for bout in truth.bouts:
                m = (truth.t >= bout["start"]) & (truth.t < bout["end"])
                results.append((bout["pattern"], classify_path(truth.t[m], truth.x[m], truth.y[m])[0]))
    for label in ("direct", "pacing", "lapping", "random"):
        assert np.mean([a == b for a, b in results if a == label]) >= 0.95, label


def _bouts_of(legs, pause_s):
    """Each leg (a list of corners) one bout, with ``pause_s`` between bouts (a stop to turn on the spot)."""
    bouts, t0 = [], 0.0
    for corners in legs:
        t, x, y = _polyline(corners, pause_s=0.0)
        label, confidence = classify_path(t, x, y)
        path = BoutPath(tuple(t + t0), tuple(x), tuple(y))
        bouts.append(Bout(t0, t0 + float(t[-1]), 0.8, float(t[-1]), path, label, confidence))
        t0 += float(t[-1]) + pause_s
    return bouts


def test_a_random_walk_with_stops_is_random_as_a_whole():
    """Straight legs to many places with a 2 s stop to turn at each: every bout is direct, the episode is not."""
    corners = [(0, 0), (5, 0), (6, 4), (1, 6), (-2, 2), (2, -3)]
    bouts = _bouts_of([[a, b] for a, b in itertools.pairwise(corners)], pause_s=2.0)
    assert {b.pattern for b in bouts} == {"direct"}
    assert recording_pattern(bouts).label == "random"
    # with long pauses the legs are separate trips: each one a direct trip
    assert (
        recording_pattern(_bouts_of([[a, b] for a, b in itertools.pairwise(corners)], pause_s=30.0)).label == "direct"
    )


def test_turning_round_on_the_spot_between_bouts_is_not_circling():
    """Out and back, a turn on the spot, a few steps on: the turns add up to a lap but nobody circled."""
    bouts = _bouts_of([[(0, 0), (10, 0), (10, 0.6), (0, 0.6)], [(0, 0.6), (-0.3, -0.9)]], pause_s=2.0)
    assert recording_pattern(bouts).label != "lapping"
