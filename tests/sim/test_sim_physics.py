"""Physics of the simulator against known answers (noise-free internals)."""

from __future__ import annotations

import numpy as np
import pytest

from carewatch.signal.types import STANDARD_GRAVITY_MPS2 as G
from carewatch.sim import simulate
from carewatch.sim.motion import Gait, evaluate, integrate_path, mount_matrix, specific_force
from carewatch.sim.plan import Plan
from carewatch.sim.simulation import prepare

D_M = 0.1
FS_HZ = 1000.0


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def _rot_axis(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    u = np.stack([np.cos(axis), np.sin(axis), np.zeros_like(axis)], -1)
    k = np.zeros((len(axis), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -u[:, 2], u[:, 1], -u[:, 0]
    k = k - np.transpose(k, (0, 2, 1))
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * k @ k


def _run(plan: Plan, gait: Gait = Gait(), mount: np.ndarray = np.eye(3), fs: float = FS_HZ):
    t = np.arange(int(plan.cursor_s * fs) + 1) / fs
    kin = evaluate(plan, gait, t)
    return t, kin, specific_force(kin, mount, D_M)


def test_still_board_reads_gravity_along_mount_tilt():
    mount = mount_matrix(0.1, -0.15)
    plan = Plan()
    plan.rest(2.0)
    _, _, force = _run(plan, mount=mount)
    expected = mount.T @ np.array([0.0, 0.0, G])
    np.testing.assert_allclose(np.linalg.norm(force, axis=2), G, atol=1e-12)
    np.testing.assert_allclose(force[:, 0], np.broadcast_to(expected, force[:, 0].shape), atol=1e-12)
    np.testing.assert_allclose(force[:, 1], force[:, 0], atol=1e-12)


def test_yaw_acceleration_gives_tangential_difference():
    plan = Plan()
    plan.rest(0.5)
    plan.turn(np.pi, 1.5, "pacing")
    plan.rest(0.5)
    _, kin, force = _run(plan)
    assert np.abs(kin.yaw_accel).max() > 5.0
    np.testing.assert_allclose(force[:, 0, 1] - force[:, 1, 1], kin.yaw_accel * D_M, atol=1e-12)
    np.testing.assert_allclose(force[:, 0, 0] - force[:, 1, 0], -(kin.yaw_rate**2) * D_M, atol=1e-12)


def test_constant_turn_rate_gives_centripetal_difference():
    plan = Plan()
    plan.lap(1.5, 2.0, 0.8, 1.0, "lapping")
    t, kin, force = _run(plan)
    plateau = (t > 6.0) & (t < 14.0)
    omega = kin.yaw_rate[plateau]
    assert np.ptp(omega) < 1e-9 and omega.mean() > 0.4
    np.testing.assert_allclose(force[plateau, 0, 0] - force[plateau, 1, 0], -(omega**2) * D_M, atol=1e-12)
    np.testing.assert_allclose(force[plateau, 0, 1] - force[plateau, 1, 1], 0.0, atol=1e-12)
    # centre: centripetal v * omega along the body y axis
    np.testing.assert_allclose(force[plateau].mean(axis=1)[:, 1], kin.speed[plateau] * omega, atol=1e-12)


def test_sensor_forces_match_numerical_second_derivative():
    """Rotation (tilt, yaw, coupling), translation and gravity all consistent."""
    mount = mount_matrix(0.12, -0.08, 0.05)
    plan = Plan()
    plan.rest(0.3)
    plan.turn(1.0, 1.2, "direct")
    plan.walk(3.0, 0.9, 1.0, "direct", bends=((0.5, 0.6, 1.5),), stop=False)
    plan.fall(np.deg2rad(80), 0.7, 0.6, 0.6, 0.12)
    plan.rest(0.3)
    plan.stand_up(2.0)
    plan.turn(-2.0, 1.5, "direct")
    plan.lie_down(1.5, 0.2, 0.4, 3.0)
    plan.rest(0.3)
    t, kin, force = _run(plan, mount=mount)
    x, y, _ = integrate_path(kin, 1.0 / FS_HZ)
    z = plan.height.evaluate(t)[0]
    rot = _rot_z(kin.yaw) @ _rot_axis(kin.axis, kin.tilt) @ mount
    for i, r in enumerate(([D_M / 2, 0, 0], [-D_M / 2, 0, 0])):
        p = np.stack([x, y, z], -1) + rot @ np.array(r)
        accel = (p[2:] - 2 * p[1:-1] + p[:-2]) * FS_HZ**2
        expected = np.einsum("nij,nj->ni", rot[1:-1], force[1:-1, i]) - np.array([0, 0, G])
        assert np.abs(accel - expected).max() < 2e-3 * np.abs(expected).max()


def _orientation(kin, mount):
    if kin.trunk is None:
        return _rot_z(kin.yaw) @ _rot_axis(kin.axis, kin.tilt) @ mount
    roll, pitch = kin.trunk.roll[0], kin.trunk.pitch[0]  # a real trunk's gait: G = Rx(roll) Ry(pitch)
    gait = _rot_axis(np.zeros_like(roll), roll) @ _rot_axis(np.full_like(pitch, np.pi / 2), pitch)
    return _rot_z(kin.yaw) @ gait @ _rot_axis(kin.axis, kin.tilt) @ mount


@pytest.mark.parametrize("scenario", ["pacing", "lapping", "fall"])
def test_integrated_sensor_average_reproduces_speed(scenario):
    setup = prepare(scenario, 3, 60.0, "steps")
    t = np.arange(int(60.0 * 162.0)) / 162.0
    kin = evaluate(setup.plan, setup.gait, t)
    avg = specific_force(kin, setup.mount, D_M).mean(axis=1)
    world = np.einsum("nij,nj->ni", _orientation(kin, setup.mount), avg) - np.array([0, 0, G])
    v = np.cumsum((world[1:, :2] + world[:-1, :2]) / 2, axis=0) / 162.0
    truth = simulate(scenario, seed=3, duration_s=60.0).truth
    assert truth.speed.max() > 0.5
    assert np.abs(np.hypot(v[:, 0], v[:, 1]) - truth.speed[1:]).max() < 2e-3


def test_ideal_counts_decode_to_specific_force():
    sim = simulate("sit", seed=4, ideal=True, duration_s=60.0)
    setup = prepare("sit", 4, 60.0, "steps")
    force = specific_force(evaluate(setup.plan, setup.gait, sim.recording.t), setup.mount, D_M)
    cal = sim.calibration
    decoded = (sim.recording.samples.reshape(-1, 6) - cal.zero_counts) / cal.counts_per_mps2
    assert np.abs(decoded - force.reshape(-1, 6)).max() <= 0.5 / cal.counts_per_mps2[0] + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fall_clips_the_adc(seed):
    sim = simulate("fall", seed=seed)
    counts = sim.recording.samples
    assert len(sim.truth.falls) == 1
    impact = sim.truth.falls[0]
    near = np.abs(sim.recording.t - impact) < 0.2
    assert (counts[near] == 1023).any() or (counts[near] == 0).any()
    assert not ((counts[~near] == 1023).any() or (counts[~near] == 0).any())


def test_fall_peak_and_lying_afterwards():
    for seed in range(5):
        sim = simulate("fall", seed=seed, ideal=True, duration_s=60.0)
        a = (sim.recording.samples.reshape(-1, 6) - sim.calibration.zero_counts) / sim.calibration.counts_per_mps2
        impact = sim.truth.falls[0]
        after = sim.recording.t > impact + 0.2
        assert sim.truth.still[after].all()
        assert sim.recording.t[after][-1] - sim.recording.t[after][0] >= 10.0
        fall = next(x for x in sim.truth.activities if x["type"] == "fall")
        assert 0.5 <= fall["end"] - fall["start"] <= 1.0
        # lying: gravity no longer along the board normal
        assert abs(a[after][:, 2].mean()) < 0.6 * G


def test_sit_and_lie_stay_below_two_g():
    for name in ("sit", "lie"):
        for seed in range(4):
            plan_sim = simulate(name, seed=seed, ideal=True, gait="smooth")
            a = (
                plan_sim.recording.samples.reshape(-1, 6) - plan_sim.calibration.zero_counts
            ) / plan_sim.calibration.counts_per_mps2
            assert np.linalg.norm(a[:, :3], axis=1).max() < 2.0 * G
            assert plan_sim.truth.falls == []


def test_smooth_gait_cruise_reads_like_stillness():
    plan = Plan()
    plan.walk(10.0, 1.0, 1.0, "direct")
    t, kin, force = _run(plan)
    cruise = (t > 2.0) & (t < 8.0)
    assert np.abs(kin.speed[cruise] - 1.0).max() < 1e-12
    np.testing.assert_allclose(force[cruise, 0], np.broadcast_to([0, 0, G], force[cruise, 0].shape), atol=1e-12)


def test_fall_impact_peak_between_3_and_8_g():
    for seed in range(8):
        setup = prepare("fall", seed, 60.0, "steps")
        t = np.arange(int(60.0 * 162.0)) / 162.0
        force = specific_force(evaluate(setup.plan, setup.gait, t), setup.mount, D_M)
        magnitude = np.linalg.norm(force, axis=2).max(axis=1) / G
        impact = setup.plan.falls[0]
        near = np.abs(t - impact) < 0.3
        assert 3.0 <= magnitude[near].max() <= 8.0
        assert magnitude[~near].max() < 2.0
        assert (magnitude > 2.0).sum() / 162.0 <= 0.15
