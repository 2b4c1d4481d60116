"""Tests for the fall detector (synthetic signals) and its SisFall evaluation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from carewatch.bench.corpus import default_sisfall_root
from carewatch.bench.sisfall import (
    SISFALL_TUNED_PARAMS,
    SISFALL_UPRIGHT,
    evaluate_sisfall_falls,
    find_trials,
    format_report,
    load_trials,
    sisfall_detector,
    sisfall_report,
)
from carewatch.signal.falls import RULES, FallDetector, detect_falls
from carewatch.signal.types import STANDARD_GRAVITY_MPS2 as G

FS = 162.0
SISFALL = default_sisfall_root()
UP = np.array([0.0, 0.0, 1.0])
SIDE = np.array([1.0, 0.0, 0.0])
BACK = np.array([0.0, 1.0, 0.0])
SEATED = np.array([np.sin(np.radians(25.0)), 0.0, np.cos(np.radians(25.0))])


def _posture(direction: np.ndarray, seconds: float, noise_g: float, rng) -> np.ndarray:
    """Still (or noisy) specific force along ``direction``, m/s²."""
    n = int(round(seconds * FS))
    return G * (direction + rng.normal(0.0, noise_g, (n, 3)))


def _turn(start: np.ndarray, end: np.ndarray, seconds: float, unsupported_g: float = 0.0) -> np.ndarray:
    """Gravity direction rotating from ``start`` to ``end`` (unit vectors); with ``unsupported_g``, |a|
    dips by up to that much in the middle (a body falling, not lowered)."""
    w = np.linspace(0.0, 1.0, int(round(seconds * FS)))[:, None]
    v = (1 - w) * start + w * end
    return G * (1.0 - unsupported_g * np.sin(np.pi * w)) * v / np.linalg.norm(v, axis=1, keepdims=True)


def _impact(direction: np.ndarray, peak_g: float = 4.0) -> np.ndarray:
    """A 60 ms impact pulse on top of gravity along ``direction``."""
    shape = np.hanning(int(0.06 * FS))[:, None]
    return G * (direction + shape * peak_g * np.array([0.5, 0.3, 0.8]))


def _clip(acc: np.ndarray, limit_g: float = 3.0) -> np.ndarray:
    """Per-axis clipping of our ±3 g board."""
    return np.clip(acc, -limit_g * G, limit_g * G)


def _fall(
    rng,
    after_s: float = 8.0,
    turn: bool = True,
    after_noise_g: float = 0.01,
    before_s: float = 5.0,
    start=UP,
    end=None,
    peak_g: float = 4.0,
    before_noise_g: float = 0.15,
    unsupported_g: float = 0.5,
) -> tuple[np.ndarray, float]:
    """``start`` posture (walking), 0.4 s turn falling (|a| down to ``1 - unsupported_g`` g), impact,
    then ``end`` posture (default lying on the side, still); returns signal and impact time."""
    end = (SIDE if turn else start) if end is None else end
    parts = [_posture(start, before_s, before_noise_g, rng), _turn(start, end, 0.4, unsupported_g)]
    impact_t = sum(len(p) for p in parts) / FS + 0.03
    parts += [_impact(end, peak_g), _posture(end, after_s, after_noise_g, rng)]
    return _clip(np.concatenate(parts)), impact_t


def _walk(direction: np.ndarray, seconds: float, rng, cadence_hz: float = 1.8) -> np.ndarray:
    """Walking: a 0.3 g bounce along ``direction`` at step rate, sway and noise, m/s²."""
    t = np.arange(int(round(seconds * FS))) / FS
    bounce = 0.3 * np.sin(2 * np.pi * cadence_hz * t)[:, None] * direction
    sway = 0.1 * np.sin(np.pi * cadence_hz * t)[:, None] * np.cross(direction, [0.3, 0.9, 0.3])
    return G * (direction + bounce + sway + rng.normal(0.0, 0.03, (len(t), 3)))


def _soft_peak_g() -> float:
    """Peak |a| in g of ``_impact(SIDE, 0.8)``: between the two impact thresholds."""
    return float(np.linalg.norm(_impact(SIDE, 0.8), axis=1).max() / G)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_impact_turn_and_stillness_is_one_fall(rng):
    acc, impact_t = _fall(rng)
    detector = FallDetector()
    assert detector.detect(acc, FS) is detector
    assert len(detector.falls_) == 1
    event = detector.falls_[0]
    assert event.kind == "fall"
    assert event.t_s == pytest.approx(impact_t, abs=0.02)
    assert 2.5 < event.peak_g <= 3.0 * np.sqrt(3) + 1e-9
    assert event.orientation_change_deg == pytest.approx(90, abs=10)
    assert event.tilt_before_deg < 15 and event.tilt_after_deg == pytest.approx(90, abs=5)
    assert event.lying_fraction == 1.0 and event.rule == "impact+lying"
    assert 2.0 <= event.still_after_s <= 2.1


def test_fall_as_a_dict_has_the_keys_of_result_json(rng):
    acc, _ = _fall(rng)
    detector = FallDetector().detect(acc, FS)
    (event,) = detector.falls_
    document = event.as_dict()
    assert list(document) == [
        "type",
        "t",
        "peak_g",
        "rule",
        "orientation_change_deg",
        "tilt_before_deg",
        "tilt_after_deg",
        "lying_fraction",
        "still_after_s",
        "activity_after_g",
    ]
    assert document["type"] == "fall" and document["t"] == event.t_s and document["rule"] == event.rule
    assert event.evidence() == {k: v for k, v in document.items() if k not in ("type", "t")}


def test_impact_without_orientation_change_is_not_a_fall(rng):
    acc, _ = _fall(rng, turn=False)
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ == 1 and detector.falls_ == []


def test_slow_turn_without_impact_is_not_a_fall(rng):
    acc = np.concatenate([_posture(UP, 5, 0.01, rng), _turn(UP, SIDE, 3.0), _posture(SIDE, 8, 0.01, rng)])
    assert detect_falls(acc, FS) == []


def test_struggling_on_the_floor_is_a_fall(rng):
    # Changed expectation: this used to be "impact and turn followed by
    # movement is not a fall".  Lying with activity (0.3 g of movement while
    # the posture stays lying) is a person struggling on the floor; the
    # posture that persists, not stillness, is the evidence.
    acc, impact_t = _fall(rng, after_noise_g=0.3)
    events = detect_falls(acc, FS)
    assert len(events) == 1 and events[0].rule == "impact+lying"
    assert events[0].activity_after_g > 0.1
    assert events[0].t_s == pytest.approx(impact_t, abs=0.02)


def test_impact_and_turn_then_getting_up_and_walking_is_not_a_fall(rng):
    acc, _impact_t = _fall(rng, after_s=1.5)
    acc = np.concatenate([acc, _turn(SIDE, UP, 0.5), _posture(UP, 8, 0.3, rng)])
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ >= 1 and detector.falls_ == []


def test_roll_while_already_lying_is_not_a_fall(rng):
    # D14-like: lying on the back, a 2.5 g bump and a 90° turn to the side.
    # The board's calibration states z up: the posture before is lying.
    acc, _ = _fall(rng, start=BACK, end=SIDE, peak_g=2.5, before_noise_g=0.01)
    detector = FallDetector(upright_direction=UP).detect(acc, FS)
    assert detector.n_candidates_ == 1 and detector.falls_ == []
    assert detector.upright_.source == "calibration"
    # The pre-impact posture gate is what rejects it.
    assert len(detect_falls(acc, FS, upright_direction=UP, upright_max_deg=120.0)) == 1


def test_roll_in_bed_after_walking_is_not_a_fall(rng):
    # Nothing stated: the walking earlier in the recording says which way is up.
    lying, _ = _fall(rng, start=BACK, end=SIDE, peak_g=2.5, before_noise_g=0.01)
    acc = np.concatenate([_walk(UP, 20.0, rng), _turn(UP, BACK, 3.0), lying])
    detector = FallDetector().detect(acc, FS)
    assert detector.upright_.source == "walking" and detector.falls_ == []
    assert np.dot(detector.upright_.direction, UP) > np.cos(np.radians(5.0))


def test_soft_fall_with_big_posture_change_is_a_fall(rng):
    peak = _soft_peak_g()
    assert 1.5 < peak < 2.0
    acc, impact_t = _fall(rng, peak_g=0.8)
    events = detect_falls(acc, FS)
    assert len(events) == 1 and events[0].rule == "soft fall"
    assert events[0].peak_g == pytest.approx(peak, abs=0.05)
    assert events[0].t_s == pytest.approx(impact_t, abs=0.02)
    assert detect_falls(acc, FS, soft_impact_threshold_g=2.0) == []


def test_soft_impact_needs_lying_that_persists(rng):
    # The same soft landing, but up again after 1.5 s: a stumble into a sofa.
    acc, _ = _fall(rng, peak_g=0.8, after_s=1.5)
    acc = np.concatenate([acc, _turn(SIDE, UP, 0.5), _posture(UP, 8, 0.15, rng)])
    assert detect_falls(acc, FS) == []


def test_sitting_down_quickly_is_not_a_fall(rng):
    # Walking, a quick drop into a chair (3 g, the trunk/foot tilts 25°), sitting.
    acc, _ = _fall(rng, end=SEATED, peak_g=3.0)
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ >= 1 and detector.falls_ == []
    acc, _ = _fall(rng, end=SEATED, peak_g=0.8)
    assert detect_falls(acc, FS) == []


def test_upright_direction_is_the_wearing_frame(rng):
    # The same fall seen by a device worn with its y axis down (SisFall).
    acc, _ = _fall(rng)
    to_sisfall = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # z -> -y
    rotated = acc @ to_sisfall.T
    assert len(detect_falls(rotated, FS)) == 1  # upright from the recording's first posture
    assert len(detect_falls(rotated, FS, upright_direction=SISFALL_UPRIGHT)) == 1
    # A wrong statement is trusted when nothing in the recording contradicts it: "already lying".
    assert detect_falls(rotated, FS, upright_direction=UP) == []
    assert FallDetector(upright_direction=(0, -2, 0)).upright_direction == (0.0, -1.0, 0.0)
    assert FallDetector().upright_direction is None
    with pytest.raises(ValueError):
        FallDetector(upright_direction=(0, 0, 0))
    with pytest.raises(ValueError):
        FallDetector(upright_direction=(0, 1))


def test_slow_descent_before_impact_counts_as_upright(rng):
    # Leaning forward over 1.2 s before the impact: the most upright second of
    # the before-window is still upright.  The last 0.2 s are the body falling.
    lean = np.array([np.sin(np.radians(70.0)), 0.0, np.cos(np.radians(70.0))])
    parts = [_posture(UP, 3, 0.05, rng), _turn(UP, lean, 1.2), _turn(lean, SIDE, 0.2, 0.5)]
    impact_t = sum(len(p) for p in parts) / FS + 0.03
    acc = _clip(np.concatenate([*parts, _impact(SIDE), _posture(SIDE, 8, 0.01, rng)]))
    events = detect_falls(acc, FS)
    assert len(events) == 1 and events[0].t_s == pytest.approx(impact_t, abs=0.02)
    assert events[0].tilt_before_deg < 30


def test_jogging_with_clipped_peaks_is_not_a_fall(rng):
    t = np.arange(int(30 * FS)) / FS
    bounce = 2.5 * np.maximum(np.sin(2 * np.pi * 2.8 * t), 0) ** 4
    acc = _clip(G * (UP + bounce[:, None] * np.array([0.3, 0.2, 1.0]) + rng.normal(0, 0.1, (len(t), 3))))
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ > 50 and detector.falls_ == []


def test_recording_ending_soon_after_impact_uses_what_is_there(rng):
    acc, impact_t = _fall(rng, after_s=1.2)
    events = detect_falls(acc, FS)
    assert len(events) == 1
    assert events[0].t_s == pytest.approx(impact_t, abs=0.02)
    assert 0.5 <= events[0].still_after_s < 2.0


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
    acc = np.concatenate([first[: int((t1 + 0.3) * FS)], bounce, first[int((t1 + 0.3) * FS) :], second])
    events = detect_falls(acc, FS)
    assert [round(e.t_s, 1) for e in events] == [round(t1, 1), round(len(first) / FS + len(bounce) / FS + t2, 1)]


def test_parameters_are_honoured(rng):
    acc, _ = _fall(rng)
    # Changed: a high impact_threshold_g alone no longer suffices, the soft
    # rule still sees a >= 1.5 g impact followed by lying.
    assert detect_falls(acc, FS, impact_threshold_g=6.0)[0].rule == "soft fall"
    assert detect_falls(acc, FS, impact_threshold_g=6.0, soft_impact_threshold_g=6.0) == []
    assert detect_falls(acc, FS, orientation_change_deg=120.0) == []
    # Lying but not still is still a fall; not lying (nor reclined) and not still is not.
    assert len(detect_falls(acc, FS, still_threshold_g=0.001)) == 1
    assert detect_falls(acc, FS, still_threshold_g=0.001, lying_min_deg=100.0)[0].rule == "impact+reclined"
    assert detect_falls(acc, FS, still_threshold_g=0.001, lying_min_deg=100.0, reclined_min_deg=100.0) == []
    assert detect_falls(acc, FS, upright_max_deg=0.0) == []
    assert detect_falls(acc, FS, lying_fraction=1.01, still_threshold_g=0.001) == []
    # Without its descent a hard impact is no fall; the soft rule asks its own descent.
    assert detect_falls(acc, FS, impact_descent_min_mps=10.0)[0].rule == "soft fall"
    assert detect_falls(acc, FS, impact_descent_min_mps=10.0, descent_min_mps=10.0) == []
    assert set(RULES) == {"impact+lying", "impact+still", "soft fall", "impact+reclined"}


def test_fall_ending_sitting_still_uses_the_stillness_rule(rng):
    slumped = np.array([np.sin(np.radians(50.0)), 0.0, np.cos(np.radians(50.0))])
    acc, _ = _fall(rng, end=slumped)
    events = detect_falls(acc, FS)
    assert len(events) == 1 and events[0].rule == "impact+still"
    # Changed: moving while reclined at 50° (propped up on the floor) is a fall too.
    acc, _ = _fall(rng, end=slumped, after_noise_g=0.3)
    assert [e.rule for e in detect_falls(acc, FS)] == ["impact+reclined"]
    assert detect_falls(acc, FS, reclined_min_deg=55.0) == []


@pytest.mark.slow
def test_a_day_of_walking_at_162_hz_gives_no_fall(rng):
    """A whole day in one call (how fast: `carewatch bench speed`, which includes the fall detector)."""
    n = int(24 * 3600 * FS)
    t = np.arange(n) / FS
    acc = np.empty((n, 3))
    acc[:] = UP * G
    acc[:, 2] += G * 2.0 * np.maximum(np.sin(2 * np.pi * 1.9 * t), 0) ** 6 * ((t % 3600) < 1800)
    acc += rng.normal(0.0, 0.05 * G, (n, 3))
    detector = FallDetector()
    detector.detect(_clip(acc), FS)
    assert detector.n_candidates_ > 10_000 and detector.falls_ == []


def test_quiet_signal_has_no_candidates():
    detector = FallDetector().detect(np.tile(UP * G, (1000, 1)), FS)
    assert detector.n_candidates_ == 0 and detector.falls_ == []


def test_bad_shape_is_rejected():
    with pytest.raises(ValueError):
        FallDetector().detect(np.zeros((100, 2)), FS)


# ----------------------------------------------------------------- SisFall
FIXED_MISSES = {
    "F10_SA01_R05": "soft fall",
    "F13_SA01_R02": "soft fall",
    "F11_SA01_R01": "impact+lying",
    "F14_SA01_R03": "impact+lying",
}
"""Falls the impact-turn-stillness detector missed, and the rule that now finds them."""
FIXED_FALSE_ALARMS = ["D14_SA01_R04", "D14_SA01_R05", "D14_SE01_R03"]
"""Rolls while lying that the old default (R04, SE01_R03) or tuned preset (R05) flagged."""
SUBSET = [
    "F01_SA01_R01",
    "F03_SA01_R02",
    "F05_SA01_R01",
    "F08_SA01_R03",
    "F15_SA01_R01",
    "D04_SA01_R01",
    "D07_SE01_R01",
    "D10_SA01_R01",
    "D12_SA01_R02",
    "D13_SA01_R01",
    "D18_SA01_R01",
    "D19_SA01_R01",
    *FIXED_MISSES,
    *FIXED_FALSE_ALARMS,
]
needs_sisfall = pytest.mark.skipif(SISFALL is None, reason="shared/data/sisfall not found")


@pytest.fixture(scope="module")
def sisfall_subset(tmp_path_factory) -> Path:
    """A SisFall folder of links to a few real trials (the data stays read-only)."""
    if SISFALL is None:
        pytest.skip("shared/data/sisfall not found beside the repository")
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
    assert result["by_code"]["D14"] == {"n": 3, "correct": 3, "rate": 1.0, "wrong": []}
    rules = {f["name"]: f["events"][0]["rule"] for f in result["files"] if f["name"] in FIXED_MISSES}
    assert rules == FIXED_MISSES


def test_sisfall_evaluation_uses_the_sisfall_upright_direction(sisfall_subset):
    # A detector given without it gets it, as a calibration would state it.
    given = FallDetector(soft_impact_threshold_g=2.0)
    result = evaluate_sisfall_falls(sisfall_subset, detector=given)
    assert given.upright_direction is None  # not changed
    missed = sorted(f["name"] for f in result["files"] if f["is_fall"] and not f["predicted"])
    assert missed == ["F10_SA01_R05", "F13_SA01_R02"]  # the soft falls
    # A calibration that wrongly states z up is overruled only where the wearer walks first.
    z_up = evaluate_sisfall_falls(sisfall_subset, upright_direction=UP)
    found = sorted(f["name"] for f in z_up["files"] if f["is_fall"] and f["predicted"])
    assert found == ["F01_SA01_R01", "F03_SA01_R02", "F05_SA01_R01"]  # falls while walking or jogging


def test_sisfall_default_finds_the_slow_fall_forward(sisfall_subset, tmp_path):
    # F10_SA01_R02 is the file before_s = 3 s was first chosen on; it is the default now and
    # nothing is tuned on SisFall.
    assert SISFALL_TUNED_PARAMS == {}
    (tmp_path / "SA01").mkdir()
    name = "F10_SA01_R02.txt.gz"
    (tmp_path / "SA01" / name).symlink_to(SISFALL / "SA01" / name)
    (trial,) = load_trials(tmp_path)
    assert len(sisfall_detector().detect(trial.acc_mps2, trial.sampling_hz).falls_) == 1
    assert sisfall_detector(before_s=1.5).detect(trial.acc_mps2, trial.sampling_hz).falls_ == []


def test_sisfall_fall_time_is_inside_the_recording(sisfall_subset):
    trials = load_trials(sisfall_subset, clip_g=3.0)
    fall = next(t for t in trials if t.name == "F01_SA01_R01")
    events = detect_falls(fall.acc_mps2, fall.sampling_hz, upright_direction=SISFALL_UPRIGHT)
    assert len(events) == 1 and 1.0 < events[0].t_s < 14.0
    assert np.abs(fall.acc_mps2).max() <= 3.0 * G


def test_find_trials_prefers_plain_text(tmp_path):
    (tmp_path / "SA01").mkdir()
    for name in ["D01_SA01_R01.txt", "D01_SA01_R01.txt.gz", "F02_SA01_R03.txt.gz", "notes.txt"]:
        (tmp_path / "SA01" / name).write_bytes(b"")
    assert [p.name for p in find_trials(tmp_path)] == ["D01_SA01_R01.txt", "F02_SA01_R03.txt.gz"]


def test_sisfall_report_has_default_and_loso(sisfall_subset):
    report = sisfall_report(sisfall_subset)
    assert set(report) == {"clip 3 g", "unclipped"}
    for results in report.values():
        assert set(results) == {"default", "loso"}  # no "tuned": nothing is tuned on SisFall
        assert set(results["loso"]["chosen"]) == {"SA01", "SE01"}
    text = format_report(report)
    # Changed: the report is markdown now.
    assert "**[clip 3 g] default**: sensitivity 100.0 %" in text and "| F05 |" in text
    assert "| clip 3 g | default | 100.0 % (" in text
    assert "parameters chosen without SA01" in text
