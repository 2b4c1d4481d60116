"""The physical mechanisms that separate falls from sitting, getting up and sitting down from the
activities that look like them (issue 22): a quick lie-down on a bed (the hips stay on the
mattress: no descent), a collapse into a chair (a descent and an impact, but the trunk stays
upright), a backward fall while sitting down (ends reclined on the floor, moving) and a fall while
getting up (the trunk leans forward for seconds first).

Synthetic signals for the physics, SisFall's SA01 and SE01 for the real activities.
"""

from __future__ import annotations

import numpy as np
import pytest

from carewatch.bench.corpus import default_sisfall_root
from carewatch.bench.sisfall import (
    ACTIVITY_MEASUREMENTS,
    activity_table,
    format_activity_table,
    load_trials,
    main,
    sisfall_detector,
)
from carewatch.signal.falls import FallDetector, detect_falls
from carewatch.signal.types import STANDARD_GRAVITY_MPS2 as G

FS = 100.0
UP = np.array([0.0, 0.0, 1.0])
SIDE = np.array([1.0, 0.0, 0.0])
BACK = np.array([0.0, -1.0, 0.0])
SISFALL = default_sisfall_root()


def _tilted(degrees: float, towards=SIDE) -> np.ndarray:
    """UP tilted by ``degrees`` towards ``towards``."""
    return np.cos(np.radians(degrees)) * UP + np.sin(np.radians(degrees)) * towards


SEATED = _tilted(20.0)


def _n(seconds: float) -> int:
    return int(round(seconds * FS))


def _still(direction: np.ndarray, seconds: float, rng, noise_g: float = 0.01) -> np.ndarray:
    return G * (direction + rng.normal(0.0, noise_g, (_n(seconds), 3)))


def _turn(start: np.ndarray, end: np.ndarray, seconds: float, unsupported_g: float = 0.0) -> np.ndarray:
    """Gravity turning from ``start`` to ``end``; |a| dips by up to ``unsupported_g`` (a body falling)."""
    w = np.linspace(0.0, 1.0, _n(seconds))[:, None]
    v = (1 - w) * start + w * end
    return G * (1.0 - unsupported_g * np.sin(np.pi * w)) * v / np.linalg.norm(v, axis=1, keepdims=True)


def _bump(direction: np.ndarray, peak_g: float) -> np.ndarray:
    """A 100 ms contact of ``peak_g`` in all (1 g + a half-sine) along ``direction``."""
    shape = np.sin(np.linspace(0.0, np.pi, _n(0.1)))[:, None]
    return G * direction * (1.0 + (peak_g - 1.0) * shape)


def _clip(acc: np.ndarray) -> np.ndarray:
    return np.clip(acc, -3 * G, 3 * G)


@pytest.fixture
def rng():
    return np.random.default_rng(22)


# ----------------------------------------------------------------- lying down quickly on a bed
def test_quick_lie_down_with_a_hard_contact_is_not_a_fall(rng):
    # SisFall D13: sitting on the bed, lying back quickly; a 2.5 g contact (a heavy body on a sprung
    # mattress) passes the hard threshold, but the hips stay on the bed, so the waist is held up the
    # whole way (|a| at 1 g): no descent.  The same with a drop of the hips is a fall.
    for unsupported_g, expected in [(0.0, []), (0.4, ["impact+lying"])]:
        parts = [_still(SEATED, 5.0, rng), _turn(SEATED, BACK, 0.6, unsupported_g), _bump(BACK, 2.5)]
        acc = _clip(np.concatenate([*parts, _still(BACK, 10.0, rng)]))
        detector = FallDetector().detect(acc, FS)
        assert detector.n_candidates_ >= 1
        assert [e.rule for e in detector.falls_] == expected, unsupported_g
    # The requirement can be dropped for a board at the foot, which need not see a descent.
    assert len(detect_falls(acc, FS, impact_descent_min_mps=0.0)) == 1


def test_every_candidate_carries_its_measurements(rng):
    parts = [_still(SEATED, 5.0, rng), _turn(SEATED, BACK, 0.6), _bump(BACK, 2.5)]
    acc = _clip(np.concatenate([*parts, _still(BACK, 10.0, rng)]))
    detector = FallDetector().detect(acc, FS)
    c = detector.candidates_
    assert len(c["t_s"]) == detector.n_candidates_ == len(c["rule"])
    k = int(np.argmax(c["peak_g"]))
    assert c["rule"][k] == "" and c["descent_mps"][k] < 0.05 and c["angle"][k] > 60
    assert c["lying_fraction"][k] == 1.0 and c["reclined_fraction"][k] == 1.0
    quiet = FallDetector().detect(_still(UP, 10.0, rng), FS)
    assert quiet.n_candidates_ == 0 and len(quiet.candidates_["t_s"]) == 0


# ----------------------------------------------------------------- collapsing into a chair
def test_collapse_into_a_chair_is_not_a_fall(rng):
    # SisFall D11: trying to get up, collapsing back into the chair: a real descent (|a| down to
    # 0.5 g) and a 3.5 g impact, but the trunk ends seated (20-30°), not reclined or lying.
    lean = _tilted(35.0)
    parts = [_still(SEATED, 4.0, rng), _turn(SEATED, lean, 0.8), _turn(lean, _tilted(25.0), 0.3, 0.5)]
    acc = _clip(np.concatenate([*parts, _bump(_tilted(25.0), 3.5), _still(_tilted(25.0), 8.0, rng, 0.05)]))
    detector = FallDetector().detect(acc, FS)
    assert detector.n_candidates_ >= 1 and detector.falls_ == []
    assert detector.candidates_["descent_mps"].max() > 0.3


# ----------------------------------------------------------------- backward fall while sitting down
@pytest.mark.parametrize("tilt_deg", [48.0, 55.0])
def test_backward_fall_sitting_down_ending_propped_up_and_moving_is_a_fall(rng, tilt_deg):
    # SisFall F11: missing the chair, the hips hit the floor and the trunk stays propped on the
    # hands at 45-60°, and the person moves (tries to get up): neither lying nor still.
    propped = _tilted(tilt_deg, BACK)
    parts = [_still(UP, 4.0, rng), _turn(UP, _tilted(20.0), 0.8), _turn(_tilted(20.0), propped, 0.4, 0.6)]
    after = propped + 0.25 * np.sin(2 * np.pi * 1.5 * np.arange(_n(10.0)) / FS)[:, None] * SIDE
    acc = _clip(np.concatenate([*parts, _bump(propped, 3.0), G * (after + rng.normal(0, 0.05, after.shape))]))
    events = detect_falls(acc, FS)
    assert [e.rule for e in events] == ["impact+reclined"]
    assert events[0].activity_after_g > 0.1 and events[0].lying_fraction == 0.0


def test_sitting_back_in_an_armchair_is_not_reclined_enough(rng):
    # Dropping hard into a deep armchair (descent, 3 g) and leaning back to 35°: a seat.
    back = _tilted(35.0, BACK)
    parts = [_still(UP, 4.0, rng), _turn(UP, _tilted(20.0), 0.8), _turn(_tilted(20.0), back, 0.4, 0.6)]
    acc = _clip(np.concatenate([*parts, _bump(back, 3.0), _still(back, 10.0, rng, 0.1)]))
    assert detect_falls(acc, FS) == []


# ----------------------------------------------------------------- fall while getting up
def test_fall_while_getting_up_after_a_long_forward_lean_is_a_fall(rng):
    # SisFall F08: the trunk leans forward 65° for 2 s trying to rise, then falls forward: the
    # posture before is the seated one before the transfer, which a 3 s window still sees.
    lean = _tilted(65.0)
    parts = [_still(SEATED, 4.0, rng), _turn(SEATED, lean, 0.8), _still(lean, 2.0, rng, 0.03)]
    parts += [_turn(lean, _tilted(100.0), 0.4, 0.6), _bump(_tilted(100.0), 3.0), _still(_tilted(100.0), 10.0, rng)]
    acc = _clip(np.concatenate(parts))
    events = detect_falls(acc, FS)
    assert len(events) == 1 and events[0].tilt_before_deg < 30
    assert detect_falls(acc, FS, before_s=1.5) == []  # the old window saw only the lean


# ----------------------------------------------------------------- SisFall SA01 and SE01
needs_sisfall = pytest.mark.skipif(SISFALL is None, reason="shared/data/sisfall not found")
LYING_DOWN = ["D12_SA01_R01", "D12_SA01_R04", "D12_SE01_R02", "D12_SE01_R03"]
LYING_DOWN += [f"D13_SA01_R0{i}" for i in range(1, 6)]
FROM_SITTING = ["F11_SA01_R02", "F11_SA01_R03", "F13_SA01_R02", "F13_SA01_R05", "F14_SA01_R01", "F15_SA01_R01"]
CHAIRS = ["D10_SA01_R01", "D11_SA01_R03", "D11_SE01_R01", "D17_SE01_R04"]


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    if SISFALL is None:
        pytest.skip("shared/data/sisfall not found beside the repository")
    root = tmp_path_factory.mktemp("sisfall_mechanisms")
    for name in LYING_DOWN + FROM_SITTING + CHAIRS:
        subject = name.split("_")[1]
        (root / subject).mkdir(exist_ok=True)
        (root / subject / f"{name}.txt.gz").symlink_to(SISFALL / subject / f"{name}.txt.gz")
    return {t.name: t for t in load_trials(root)}


@needs_sisfall
def test_real_lie_downs_with_any_contact_made_hard_are_not_falls(trials):
    # Lowering both impact thresholds to 1.15 g makes every real lie-down's contact with the bed a
    # "hard impact": without the descent requirement 9 of these 9 lie-downs become falls.
    hard = {"impact_threshold_g": 1.15, "soft_impact_threshold_g": 1.15}
    lying = [trials[name] for name in LYING_DOWN]
    assert [t.name for t in lying if sisfall_detector(**hard).detect(t.acc_mps2, t.sampling_hz).falls_] == []
    without = sisfall_detector(**hard, impact_descent_min_mps=0.0)
    assert len([t for t in lying if without.clone().detect(t.acc_mps2, t.sampling_hz).falls_]) == len(lying)


@needs_sisfall
def test_real_falls_from_sitting_have_a_descent_and_chairs_are_not_falls(trials):
    for name in FROM_SITTING:
        run = sisfall_detector().detect(trials[name].acc_mps2, 200.0)
        assert len(run.falls_) == 1, name
        k = int(np.argmin(np.abs(run.candidates_["t_s"] - run.falls_[0].t_s)))
        assert run.candidates_["descent_mps"][k] >= 0.1, name
    for name in CHAIRS:
        assert sisfall_detector().detect(trials[name].acc_mps2, 200.0).falls_ == [], name


@needs_sisfall
def test_activity_table_summarises_each_code(trials, tmp_path, capsys):
    table = activity_table(list(trials.values()))
    assert set(table) == {"D10", "D11", "D12", "D13", "D17", "F11", "F13", "F14", "F15"}
    assert table["D13"]["n"] == 5 and table["D13"]["reported"] == 0
    assert table["F11"]["reported"] == 2 and table["F11"]["rules"] == {"impact+still": 2}
    assert table["F14"]["descent_mps"][0] > 0.5  # a backward fall from a chair drops the hips
    assert table["D11"]["descent_mps"][2] > 0.3 and table["D11"]["angle"][2] < 10  # a collapse stays upright
    text = format_activity_table(table)
    assert text.count("\n") == len(table) + 1 and "| D13 | 5 | 0 |" in text
    for name in ACTIVITY_MEASUREMENTS:
        assert len(table["F14"][name]) == 3
    root = tmp_path / "one" / "SA01"
    root.mkdir(parents=True)
    (root / "D13_SA01_R01.txt.gz").symlink_to(SISFALL / "SA01" / "D13_SA01_R01.txt.gz")
    assert main([str(tmp_path / "one"), "--activities"]) == 0
    assert "| D13 | 1 | 0 | 0 | - |" in capsys.readouterr().out
