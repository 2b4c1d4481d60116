"""Tests for the fall detector (synthetic signals) and its SisFall evaluation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from carewatch.behaviour.falls import FallDetector, detect_falls
from carewatch.bench.sisfall import (evaluate_sisfall_falls, find_trials, format_report,
                                     load_trials, sisfall_report)
from carewatch.signal.types import STANDARD_GRAVITY_MPS2 as G

FS = 162.0
SISFALL = Path("/work/shared/data/sisfall")
UP = np.array([0.0, 0.0, 1.0])
SIDE = np.array([1.0, 0.0, 0.0])


def _posture(direction: np.ndarray, seconds: float, noise_g: float, rng) -> np.ndarray:
    """Still (or noisy) specific force along ``direction``, m/s²."""
    n = int(round(seconds * FS))
    return G * (direction + rng.normal(0.0, noise_g, (n, 3)))


def _turn(start: np.ndarray, end: np.ndarray, seconds: float) -> np.ndarray:
    """Gravity direction rotating from ``start`` to ``end`` (unit vectors)."""
    w = np.linspace(0.0, 1.0, int(round(seconds * FS)))[:, None]
    v = (1 - w) * start + w * end
    return G * v / np.linalg.norm(v, axis=1, keepdims=True)


def _impact(direction: np.ndarray, peak_g: float = 4.0) -> np.ndarray:
    """A 60 ms impact pulse on top of gravity along ``direction``."""
    shape = np.hanning(int(0.06 * FS))[:, None]
    return G * (direction + shape * peak_g * np.array([0.5, 0.3, 0.8]))


def _clip(acc: np.ndarray, limit_g: float = 3.0) -> np.ndarray:
    """Per-axis clipping of our ±3 g board."""
    return np.clip(acc, -limit_g * G, limit_g * G)


def _fall(rng, after_s: float = 8.0, turn: bool = True, after_noise_g: float = 0.01,
          before_s: float = 5.0) -> tuple[np.ndarray, float]:
    """Walking, 0.4 s descent, impact, then lying still; returns signal and impact time."""
    end = SIDE if turn else UP
    parts = [_posture(UP, before_s, 0.15, rng), _turn(UP, end, 0.4)]
    impact_t = sum(len(p) for p in parts) / FS + 0.03
    parts += [_impact(end), _posture(end, after_s, after_noise_g, rng)]
    return _clip(np.concatenate(parts)), impact_t


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_impact_turn_and_stillness_is_one_fall(rng):
    acc, impact_t = _fall(rng)
    detector = FallDetector()
    assert detector.detect(acc, FS) is detector
    assert len(detector.events_) == 1
    event = detector.events_[0]
    assert event["type"] == "fall"
    assert event["t"] == pytest.approx(impact_t, abs=0.02)
    assert 2.5 < event["peak_g"] <= 3.0 * np.sqrt(3) + 1e-9
    assert event["orientation_change_deg"] == pytest.approx(90, abs=10)
    assert 2.0 <= event["still_after_s"] <= 2.1


def test_impact_without_orientation_change_is_not_a_fall(rng):
    acc, _ = _fall(rng, turn=False)
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ == 1 and detector.events_ == []


def test_slow_turn_without_impact_is_not_a_fall(rng):
    acc = np.concatenate([_posture(UP, 5, 0.01, rng), _turn(UP, SIDE, 3.0),
                          _posture(SIDE, 8, 0.01, rng)])
    assert detect_falls(acc, FS) == []


def test_impact_and_turn_followed_by_movement_is_not_a_fall(rng):
    acc, _ = _fall(rng, after_noise_g=0.3)
    assert detect_falls(acc, FS) == []


def test_jogging_with_clipped_peaks_is_not_a_fall(rng):
    t = np.arange(int(30 * FS)) / FS
    bounce = 2.5 * np.maximum(np.sin(2 * np.pi * 2.8 * t), 0) ** 4
    acc = _clip(G * (UP + bounce[:, None] * np.array([0.3, 0.2, 1.0])
                     + rng.normal(0, 0.1, (len(t), 3))))
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ > 50 and detector.events_ == []


def test_recording_ending_soon_after_impact_uses_what_is_there(rng):
    acc, impact_t = _fall(rng, after_s=1.2)
    events = detect_falls(acc, FS)
    assert len(events) == 1
    assert events[0]["t"] == pytest.approx(impact_t, abs=0.02)
    assert 0.5 <= events[0]["still_after_s"] < 2.0


def test_recording_ending_right_at_impact_gives_no_fall(rng):
    acc, _ = _fall(rng, after_s=0.2)
    assert detect_falls(acc, FS) == []


def test_impact_at_the_start_gives_no_fall(rng):
    acc, _ = _fall(rng, before_s=0.5)
    assert detect_falls(acc, FS) == []


def test_two_falls_and_bounces_counted_once_each(rng):
    first, t1 = _fall(rng)
    bounce = _impact(SIDE, 2.5)
    second, t2 = _fall(rng)
    acc = np.concatenate([first[: int((t1 + 0.3) * FS)], bounce, first[int((t1 + 0.3) * FS):],
                          second])
    events = detect_falls(acc, FS)
    assert [round(e["t"], 1) for e in events] == [round(t1, 1),
                                                  round(len(first) / FS + len(bounce) / FS + t2, 1)]


def test_parameters_are_honoured(rng):
    acc, _ = _fall(rng)
    assert detect_falls(acc, FS, impact_threshold_g=6.0) == []
    assert detect_falls(acc, FS, orientation_change_deg=120.0) == []
    assert detect_falls(acc, FS, still_threshold_g=0.001) == []


def test_quiet_signal_has_no_candidates():
    detector = FallDetector().detect(np.tile(UP * G, (1000, 1)), FS)
    assert detector.n_candidates_ == 0 and detector.events_ == []


def test_bad_shape_is_rejected():
    with pytest.raises(ValueError):
        FallDetector().detect(np.zeros((100, 2)), FS)


# ----------------------------------------------------------------- SisFall
SUBSET = ["F01_SA01_R01", "F03_SA01_R02", "F05_SA01_R01", "F08_SA01_R03", "F15_SA01_R01",
          "D04_SA01_R01", "D07_SE01_R01", "D10_SA01_R01", "D12_SA01_R02", "D13_SA01_R01",
          "D18_SA01_R01", "D19_SA01_R01"]


@pytest.fixture(scope="module")
def sisfall_subset(tmp_path_factory) -> Path:
    """A SisFall folder of links to a few real trials (the data stays read-only)."""
    root = tmp_path_factory.mktemp("sisfall")
    for name in SUBSET:
        subject = name.split("_")[1]
        (root / subject).mkdir(exist_ok=True)
        (root / subject / f"{name}.txt.gz").symlink_to(SISFALL / subject / f"{name}.txt.gz")
    return root


@pytest.mark.parametrize("clip_g", [3.0, None])
def test_sisfall_subset_detected_correctly(sisfall_subset, clip_g):
    result = evaluate_sisfall_falls(sisfall_subset, clip_g=clip_g)
    assert result["clip_g"] == clip_g
    assert len(result["files"]) == len(SUBSET)
    wrong = [f["name"] for f in result["files"] if f["predicted"] != f["is_fall"]]
    assert wrong == []
    assert result["overall"]["sensitivity"] == 1.0
    assert result["overall"]["specificity"] == 1.0
    assert result["by_code"]["F05"] == {"n": 1, "correct": 1, "rate": 1.0, "wrong": []}


def test_sisfall_fall_time_is_inside_the_recording(sisfall_subset):
    trials = load_trials(sisfall_subset, clip_g=3.0)
    fall = next(t for t in trials if t.name == "F01_SA01_R01")
    events = detect_falls(fall.acc_mps2, fall.sampling_hz)
    assert len(events) == 1 and 1.0 < events[0]["t"] < 14.0
    assert np.abs(fall.acc_mps2).max() <= 3.0 * G


def test_find_trials_prefers_plain_text(tmp_path):
    (tmp_path / "SA01").mkdir()
    for name in ["D01_SA01_R01.txt", "D01_SA01_R01.txt.gz", "F02_SA01_R03.txt.gz", "notes.txt"]:
        (tmp_path / "SA01" / name).write_bytes(b"")
    assert [p.name for p in find_trials(tmp_path)] == ["D01_SA01_R01.txt", "F02_SA01_R03.txt.gz"]


def test_sisfall_report_has_default_tuned_and_loso(sisfall_subset):
    report = sisfall_report(sisfall_subset)
    assert set(report) == {"clip 3 g", "unclipped"}
    for results in report.values():
        assert set(results) == {"default", "tuned", "loso"}
        assert set(results["loso"]["chosen"]) == {"SA01", "SE01"}
    text = format_report(report)
    assert "[clip 3 g] default: sensitivity" in text and "F05" in text
