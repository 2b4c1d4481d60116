"""The slipper residents of ``carewatch bench worker``: the walking asked of every window, one board throughout."""

from __future__ import annotations

import numpy as np
import pytest

from carewatch.bench.slipper import LEAD_S, TOLERANCE_S, WINDOW_S, slipper_resident
from carewatch.bench.worker import format_worker_bench, residents_per_core
from carewatch.signal.boards import BoardKind
from carewatch.signal.types import STANDARD_GRAVITY_MPS2


def _rest_gravity_errors(resident) -> list[float]:
    """|specific force| − g in the middle second of every rest longer than 3 s, with the board's calibration."""
    cal, fs = resident.calibration, resident.sampling_hz
    magnitude = np.linalg.norm((resident.counts[:, :3] - cal.zero_counts) / cal.counts_per_mps2, axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], resident.still.astype(np.int8), [0]])))
    errors = []
    for lo, hi in zip(edges[::2], edges[1::2], strict=True):
        if hi - lo > 3 * fs:
            mid, half = (lo + hi) // 2, int(fs / 2)
            errors.append(float(np.median(magnitude[mid - half : mid + half])) - STANDARD_GRAVITY_MPS2)
    return errors


@pytest.mark.parametrize("walking", [0.05, 0.30])
def test_every_window_walks_the_asked_fraction_on_one_board(walking):
    resident = slipper_resident(walking=walking, windows=2, seed=3)
    fs = resident.sampling_hz
    per = int(WINDOW_S * fs)
    assert resident.board == BoardKind.IMU and resident.calibration.mount == "foot"
    assert resident.counts.shape == (2 * per, 6) and resident.counts.dtype == np.int16
    assert len(resident.walking) == 2
    assert all(abs(f - walking) <= (TOLERANCE_S + 0.1) / WINDOW_S for f in resident.walking), resident.walking
    for w in range(2):  # the window's walking is inside it, beyond the worker's context
        assert resident.still[w * per : w * per + int(LEAD_S * fs)].all()
        assert resident.still[(w + 1) * per - int(LEAD_S * fs) : (w + 1) * per].all()
    # Pieces of several simulated parts, mapped onto one board: at every rest the board's calibration reads g
    # (left as drawn, another piece's accelerometer offsets would be 20 mg, 0.2 m/s², off).
    errors = _rest_gravity_errors(resident)
    assert len(errors) >= 4 and max(abs(e) for e in errors) < 0.08, errors


def test_a_walking_fraction_beyond_the_rests_is_refused():
    with pytest.raises(ValueError, match="does not fit"):
        slipper_resident(walking=0.6, windows=1, seed=1)


def test_the_cost_table_has_a_row_per_board():
    per = {
        "windows": 4,
        "median_s": 0.2,
        "p95_s": 0.3,
        "read_s": 0.03,
        "analyse_s": 0.15,
        "write_s": 0.02,
        "pipeline_s": 0.12,
        "pipeline_share": 0.6,
        "cpu_median_s": 0.1,
        "read_cpu_s": 0.01,
        "analyse_cpu_s": 0.08,
        "write_cpu_s": 0.01,
        "frames_per_window": 68640,
        "load_average": 1.0,
    }
    body = {**per, "walking": {"mean": 0.12, "min": 0.02, "max": 0.2}}
    levels = [
        {**per, "walking_target": t, "walking": {"mean": t, "min": t - 0.002, "max": t + 0.002}} for t in (0.05, 0.3)
    ]
    text = format_worker_bench(
        {"patients": 2, "windows": 4, "cpus": 2, "per_window": body, "throughput": [], "slipper": levels}
    )
    assert "| clothing, two accelerometers (`mixed`) | 12.0% (2.0%–20.0%) | 4 |" in text
    assert "| slipper, IMU board, 5% walking | 5.0% (4.8%–5.2%) |" in text
    assert "| slipper, IMU board, 30% walking | 30.0% (29.8%–30.2%) |" in text
    assert residents_per_core(per) == pytest.approx(6000.0) and "| 6,000 |" in text
