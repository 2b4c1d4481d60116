"""The simulator's foot model (slipper board) and the foot pipeline on it: fast, no shared data needed."""

from __future__ import annotations

from unittest import mock

import numpy as np
import pytest

from carewatch.bench.metrics import procrustes_disparity, recording_metrics
from carewatch.errors import InputError
from carewatch.signal.calibration import clipped_samples, counts_to_mps2
from carewatch.signal.foot import FootPipeline
from carewatch.signal.types import STANDARD_GRAVITY_MPS2, Calibration, Recording
from carewatch.sim import simulate
from carewatch.sim.foot import FootGait, foot_motion


def _straight_walk(fs: float = 162.0, duration_s: float = 12.0, speed_mps: float = 0.8):
    t = np.arange(int(duration_s * fs)) / fs
    moving = (t > 2.0) & (t < duration_s - 2.0)
    x = np.cumsum(np.where(moving, speed_mps, 0.0)) / fs
    return t, x, np.zeros_like(t), np.zeros_like(t), moving


def test_foot_rests_flat_and_reads_gravity_in_stance():
    t, x, y, yaw, moving = _straight_walk()
    motion = foot_motion(
        t,
        x,
        y,
        yaw,
        moving,
        FootGait.draw(np.random.default_rng(1)),
        separation_m=0.1,
        sampling_hz=162.0,
        rng=np.random.default_rng(2),
    )
    flat = motion.flat & ~np.convolve(~motion.flat, np.ones(9), "same").astype(bool)  # away from the edges
    np.testing.assert_allclose(motion.specific_force_mps2[flat][:, :, 2], STANDARD_GRAVITY_MPS2, atol=0.05)
    assert np.abs(motion.rate_radps[flat]).max() < 0.05
    assert motion.speed_mps[flat].max() < 0.02
    swing = ~motion.flat & moving
    assert np.abs(motion.rate_radps[swing, 1]).max() > 3.0  # the swing pitches the foot hard
    assert 0.2 < motion.flat[moving].mean() < 0.5
    # The foot covers the walker's distance, in strides.
    assert motion.x[-1] == pytest.approx(x[-1], abs=0.05)


def test_sensor_pair_obeys_rigid_body_kinematics():
    t, x, y, yaw, moving = _straight_walk()
    d = 0.1
    motion = foot_motion(
        t,
        x,
        y,
        yaw,
        moving,
        FootGait.draw(np.random.default_rng(3)),
        separation_m=d,
        sampling_hz=162.0,
        rng=np.random.default_rng(4),
    )
    omega = motion.rate_radps
    alpha = np.gradient(omega, 1 / 162.0, axis=0)
    r = np.array([d, 0.0, 0.0])
    expected = np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
    measured = motion.specific_force_mps2[:, 0] - motion.specific_force_mps2[:, 1]
    swing = ~motion.flat
    for axis in range(3):  # x: centripetal, y: yaw and roll x pitch, z: pitch
        assert np.corrcoef(expected[swing, axis], measured[swing, axis])[0, 1] > 0.95, axis


def test_heel_strikes_clip_a_three_g_board():
    sim = simulate("direct", seed=4, mount="foot")
    assert sim.calibration.mount == "foot"
    clipped = clipped_samples(sim.recording.samples)
    assert 0.0 < clipped.mean() < 0.15
    walking = ~sim.truth.still
    assert clipped[walking].mean() > 5 * max(clipped[~walking].mean(), 1e-6)


def test_simulate_checks_mount_and_gyro():
    with pytest.raises(InputError) as error:
        simulate("direct", seed=1, mount="hat")
    assert error.value.field == "mount"
    with pytest.raises(InputError) as error:
        simulate("direct", seed=1, mount="foot", wear="belt")
    assert error.value.field == "wear"
    body = simulate("direct", seed=1)
    assert body.calibration.mount == "body" and body.recording.gyro_radps is None
    assert simulate("direct", seed=1, gyro=True).recording.gyro_radps is not None  # a gyroscope in clothing


@pytest.mark.parametrize("scenario", ["direct", "lapping"])
def test_foot_pipeline_on_simulated_imu_board(scenario):
    sim = simulate(scenario, seed=2, mount="foot", gyro=True)
    result = FootPipeline().run(sim.recording, sim.calibration)
    metrics = recording_metrics(sim.truth, result)
    assert metrics["whole_disparity"] < 0.01
    assert np.median(metrics["bout_speed_rel_errors"]) < 0.1
    assert metrics["pattern_hit"] and metrics["false_falls"] == 0
    flat = sim.truth.still | _flat_truth(sim)
    assert (result.stance & flat).sum() / flat.sum() > 0.7


def _flat_truth(sim) -> np.ndarray:
    acc = counts_to_mps2(sim.recording.samples, sim.calibration).mean(axis=1)
    return (np.abs(np.linalg.norm(acc, axis=1) - STANDARD_GRAVITY_MPS2) < 0.3) & (
        np.linalg.norm(sim.recording.gyro_radps, axis=1) < 0.1
    )


def test_foot_pipeline_on_simulated_two_accelerometer_board_keeps_distance():
    sim = simulate("direct", seed=2, mount="foot")
    result = FootPipeline().run(sim.recording, sim.calibration)
    truth_m = sum(b["distance_m"] for b in sim.truth.bouts)
    estimated_m = sum(b.distance_m for b in result.bouts)
    assert estimated_m == pytest.approx(truth_m, rel=0.15)
    assert len(result.bouts) == len(sim.truth.bouts) and result.events == []


@pytest.mark.slow
@pytest.mark.parametrize("scenario, block_s", [("pacing", 60.0), ("lapping", 40.0)])
def test_blocks_give_the_same_analysis(scenario, block_s):
    """Blocks are cut in rests or, in a long walk, in a stance: position and heading carry over."""
    sim = simulate(scenario, seed=5, mount="foot", gyro=True, duration_s=300)
    whole = FootPipeline(block_s=10_000).run(sim.recording, sim.calibration)
    pieces = FootPipeline(block_s=block_s).run(sim.recording, sim.calibration)
    factor = pieces.work_factor
    bounds = list(FootPipeline(block_s=block_s)._block_bounds(sim.recording, sim.calibration, factor))
    assert len(bounds) >= 3
    assert all(pieces.stance[cut] and cut % factor == 0 for _, cut in bounds[:-1])  # never mid-swing or mid-group
    assert len(pieces.bouts) == len(whole.bouts)
    np.testing.assert_allclose([b.distance_m for b in pieces.bouts], [b.distance_m for b in whole.bouts], rtol=0.02)
    assert pieces.stance.mean() == pytest.approx(whole.stance.mean(), abs=0.01)
    path = np.column_stack([pieces.x, pieces.y]).astype(float)
    assert procrustes_disparity(np.column_stack([whole.x, whole.y])[::40], path[::40]) < 0.01
    assert np.abs(np.diff(pieces.heading.astype(float))).max() < 0.5  # continuous: no 2π steps at the cuts


def test_gyroscope_offset_is_measured_at_rest():
    sim = simulate("pacing", seed=6, mount="foot", gyro=True)
    sim.recording.gyro_radps[:, 2] += 0.03  # a 1.7 °/s offset on top of the simulated part's own
    truth = np.column_stack([sim.truth.x, sim.truth.y])[::40]

    class NoBias(FootPipeline):
        def _gyro_bias(self, rate, stance, fs):
            return np.zeros(3)

    fixed = FootPipeline().run(sim.recording, sim.calibration)
    raw = NoBias().run(sim.recording, sim.calibration)
    assert procrustes_disparity(truth, np.column_stack([fixed.x, fixed.y])[::40]) < 0.03
    assert procrustes_disparity(truth, np.column_stack([raw.x, raw.y])[::40]) > 0.1


def test_uncalibrated_board_still_finds_its_stances():
    """Nominal offsets and gains read gravity ~1 m/s² off; stance uses the board's own resting |a|."""
    sim = simulate("direct", seed=2, mount="foot")
    calibrated = FootPipeline().run(sim.recording, sim.calibration)
    nominal = FootPipeline().run(sim.recording, Calibration.nominal(2, 162.0, 0.1, mount="foot"))
    assert nominal.stance.mean() > 0.8 * calibrated.stance.mean()


def test_a_stuck_channel_is_not_a_walk():
    fs, n = 162.0, int(600 * 162)
    counts = np.full((n, 2, 3), 512, dtype=np.int16)
    counts[:, :, 2] = 512 + 58  # flat on a table
    counts += np.random.default_rng(1).integers(-1, 2, counts.shape).astype(np.int16)
    counts[:, 1, 0] = 1023  # sensor 2's x stuck on the rail
    rec = Recording(t=np.arange(n) / fs, samples=counts, units="counts", sampling_hz=fs, separation_m=0.1)
    result = FootPipeline().run(rec, Calibration.nominal(2, fs, 0.1))
    assert sum(b.distance_m for b in result.bouts) < 1.0
    assert any("not integrated" in w for w in result.warnings)
    assert any("clipped" in w for w in result.warnings)


def test_a_long_foot_recording_is_made_in_chunks_cut_in_rests():
    """No cap on the length: the foot model runs a chunk at a time, cut in rests, and the pieces join as the
    whole would have been made (the foot flat and still at every cut)."""
    from carewatch.sim.foot import FootGait, foot_motion, foot_motion_in_chunks

    sim = simulate("pacing", seed=4, mount="foot", duration_s=300)
    truth, fs = sim.truth, sim.recording.sampling_hz
    args = (truth.t, truth.x, truth.y, truth.heading_rad, ~truth.still, FootGait.draw(np.random.default_rng(1)))
    whole = foot_motion(*args, separation_m=0.1, sampling_hz=fs, rng=np.random.default_rng(2))
    with mock.patch("carewatch.sim.foot.foot_motion", wraps=foot_motion) as made:
        pieces = foot_motion_in_chunks(
            *args, separation_m=0.1, sampling_hz=fs, rng=np.random.default_rng(2), chunk_s=40
        )
    assert made.call_count >= 3  # 300 s in chunks of at least 40 s, each cut in a rest
    np.testing.assert_array_equal(pieces.flat, whole.flat)
    np.testing.assert_allclose(pieces.rate_radps, whole.rate_radps, atol=1e-6)
    # a chunk's first step leaves from the walker's place at the cut, the whole's from its last footprint:
    # millimetres apart, so that step's readings differ a little, and no other
    difference = np.abs(pieces.specific_force_mps2 - whole.specific_force_mps2).max(axis=(1, 2))
    assert difference.max() < 0.5 and np.mean(difference > 0.01) < 0.01, (difference.max(), np.mean(difference > 0.01))
    assert np.abs(pieces.x - whole.x).max() < 0.2 and np.abs(pieces.y - whole.y).max() < 0.2
