"""Admin calibration fits on simulated boards with known errors."""

import numpy as np
import pytest

from carewatch.signal.calibrate import (
    ORIENTATIONS,
    capture_still,
    estimate_separation,
    fit_offsets_from_still,
    fit_six_position,
)
from carewatch.signal.types import STANDARD_GRAVITY_MPS2, Calibration
from carewatch.sim import simulate
from carewatch.sim.board import BoardErrors

FS = 162.0


def board_at_rest(errors: BoardErrors, up: np.ndarray, rng, seconds=4.0, tilt_rad=0.0):
    """Counts of a still board with board axis ``up`` (unit vector) pointing up, slightly tilted."""
    if tilt_rad:
        other = np.roll(up, 1)
        up = np.cos(tilt_rad) * up + np.sin(tilt_rad) * other
    force = np.tile(STANDARD_GRAVITY_MPS2 * up, (int(seconds * FS), 2, 1))
    return errors.to_counts(force, rng)


def axis(orientation):
    v = np.zeros(3)
    v["xyz".index(orientation[1])] = 1.0 if orientation[0] == "+" else -1.0
    return v


@pytest.fixture
def board():
    return BoardErrors.draw(2, np.random.default_rng(5))


def test_six_position_recovers_offsets_gains_and_misalignment(board):
    rng = np.random.default_rng(1)
    captures = {o: capture_still(board_at_rest(board, axis(o), rng, tilt_rad=0.01), FS) for o in ORIENTATIONS}
    fit = fit_six_position(captures, FS, separation_m=0.1)
    cal = fit.calibration
    np.testing.assert_allclose(cal.zero_counts, board.zero_counts, atol=0.6)
    np.testing.assert_allclose(cal.counts_per_mps2, board.counts_per_mps2, rtol=0.004)
    assert cal.misalignment_rad == pytest.approx(board.misalignment_rad, abs=0.003)
    assert fit.max_residual_mps2 < 0.05
    assert fit.residuals["+z"]["sensor1"]["off_axis_mps2"] == pytest.approx(STANDARD_GRAVITY_MPS2 * 0.01, abs=0.05)
    # Far better than the datasheet values the board would otherwise use.
    assert np.abs(Calibration.nominal(2).zero_counts - board.zero_counts).max() > 5


def test_six_position_refuses_a_moving_or_missing_capture(board):
    rng = np.random.default_rng(2)
    captures = {o: capture_still(board_at_rest(board, axis(o), rng), FS) for o in ORIENTATIONS}
    shaken = board_at_rest(board, axis("+x"), rng).astype(float)
    shaken[:, :, 1] += 40 * np.sin(np.linspace(0, 30, len(shaken)))[:, None]
    captures["+x"] = capture_still(shaken, FS)
    assert not captures["+x"].still and "moved" in captures["+x"].reason
    with pytest.raises(ValueError, match="not still: \\+x"):
        fit_six_position(captures, FS)
    del captures["-z"]
    with pytest.raises(ValueError, match="missing positions: -z"):
        fit_six_position(captures, FS)
    assert not capture_still(board_at_rest(board, axis("+z"), rng, seconds=1.0), FS).still


def test_offsets_from_one_still_capture(board):
    rng = np.random.default_rng(3)
    prior = Calibration(board.zero_counts + 6, board.counts_per_mps2, 0.0, 0.1)
    capture = capture_still(board_at_rest(board, axis("+z"), rng), FS)
    cal = fit_offsets_from_still(capture, "+z", prior)
    np.testing.assert_allclose(cal.zero_counts, board.zero_counts, atol=0.6)
    with pytest.raises(ValueError):
        fit_offsets_from_still(capture, "up", prior)


@pytest.mark.parametrize("separation_m", [0.06, 0.10, 0.15])
def test_separation_from_turns_on_the_spot(separation_m):
    sim = simulate("pacing", seed=3, separation_m=separation_m)
    cal = Calibration(
        sim.calibration.zero_counts, sim.calibration.counts_per_mps2, sim.calibration.misalignment_rad, None
    )
    estimate = estimate_separation(sim.recording.samples, cal, FS)
    assert estimate["separation_m"] == pytest.approx(separation_m, rel=0.1)
    assert estimate["r2"] > 0.8


def test_separation_unknown_without_turns():
    sim = simulate("none", seed=3)
    assert estimate_separation(sim.recording.samples, sim.calibration, FS)["separation_m"] is None


def _lose(counts, rng, loss, holes=()):
    """The samples that arrive when ``loss`` of them are lost at random and ``holes`` (from_s, to_s) entirely."""
    keep = rng.random(len(counts)) >= loss
    for a, b in holes:
        keep[int(a * FS) : int(b * FS)] = False
    index = np.flatnonzero(keep)
    return counts[index], index


def test_a_gap_is_missing_samples_not_movement(board):
    rng = np.random.default_rng(4)
    full = board_at_rest(board, axis("-y"), rng, seconds=3.0)
    counts, index = _lose(full, rng, 0.025)  # the demo's radio: 2 % lost, 0.5 % corrupted
    cap = capture_still(counts, FS, index=index, span_samples=len(full))
    assert cap.still and cap.verdict == "still" and cap.reason == ""
    assert cap.duration_s == pytest.approx(3.0) and 0.95 < cap.coverage < 1.0 and cap.longest_gap_s < 0.05
    np.testing.assert_allclose(cap.mean_counts, capture_still(full, FS).mean_counts, atol=0.3)
    # turned during a gap: the samples either side differ, so the spread shows it
    turned = np.concatenate([full, board_at_rest(board, axis("+x"), rng, seconds=2.0)])
    counts, index = _lose(turned, rng, 0.025, holes=[(2.7, 3.3)])
    cap = capture_still(counts, FS, index=index, span_samples=len(turned))
    assert not cap.still and cap.verdict == "moved" and "moved" in cap.reason


def test_too_few_samples_are_not_judged(board):
    rng = np.random.default_rng(5)
    full = board_at_rest(board, axis("+z"), rng, seconds=3.0)
    counts, index = _lose(full, rng, 0.59)
    cap = capture_still(counts, FS, index=index, span_samples=len(full))
    assert cap.verdict == "low_coverage" and not cap.still and 0.3 < cap.coverage < 0.5
    assert (
        cap.reason == f"only {100 * cap.coverage:.0f} % of the samples of the last 3 s arrived (at least 80 % needed)"
    )
    counts, index = _lose(full, rng, 0.0, holes=[(0.0, 1.3)])  # the board came on 1.7 s ago
    cap = capture_still(counts, FS, index=index, span_samples=len(full))
    assert cap.verdict == "long_gap" and cap.longest_gap_s == pytest.approx(1.3, abs=0.01)
    assert "no samples for 1.3 s of the last 3 s" in cap.reason
    # 80 % of the samples and no gap over a second are enough: every tenth lost, and 0.9 s in one go
    ten = board_at_rest(board, axis("+z"), rng, seconds=10.0)
    keep = np.arange(len(ten)) % 10 != 9
    keep[162:308] = False
    cap = capture_still(ten[keep], FS, index=np.flatnonzero(keep), span_samples=len(ten))
    assert cap.still and 0.8 < cap.coverage < 0.85 and cap.longest_gap_s == pytest.approx(0.9, abs=0.01)
    with pytest.raises(ValueError):
        capture_still(full, FS, index=np.arange(len(full))[::-1])


def test_implausible_calibrations_are_refused_naming_the_channel():
    """Issue 12, item 9: offsets within 0.5 g of mid-scale, gains within 20 % of nominal (±3 g, 10 bits)."""
    from dataclasses import replace

    from carewatch.errors import InputError
    from carewatch.signal.calibrate import MAX_OFFSET_COUNTS, NOMINAL_GAIN, check_plausible

    nominal = Calibration.nominal(2)
    check_plausible(nominal)
    assert pytest.approx(85.25) == MAX_OFFSET_COUNTS and pytest.approx(17.386, abs=1e-3) == NOMINAL_GAIN
    zero = nominal.zero_counts.copy()
    zero[4] += 84.0
    check_plausible(replace(nominal, zero_counts=zero))  # a part far off, still plausible
    zero[2] = 341.5  # -1 g: a capture with z horizontal claimed as z up
    with pytest.raises(InputError, match=r"a1z 341\.5 counts") as exc:
        check_plausible(replace(nominal, zero_counts=zero))
    assert exc.value.field == "zero_counts.a1z"
    gain = nominal.counts_per_mps2.copy()
    gain[3] = NOMINAL_GAIN * 9.80665  # counts per g stored as counts per m/s²
    with pytest.raises(InputError) as exc:
        check_plausible(replace(nominal, counts_per_mps2=gain))
    assert exc.value.field == "counts_per_mps2.a2x"
    for bad in (float("nan"), -NOMINAL_GAIN, NOMINAL_GAIN * 0.79):
        gain[3] = bad
        with pytest.raises(InputError):
            check_plausible(replace(nominal, counts_per_mps2=gain))
    gain[3] = NOMINAL_GAIN * 1.19
    check_plausible(replace(nominal, counts_per_mps2=gain))
