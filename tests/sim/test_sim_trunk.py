"""A real trunk in the simulator: sway relative to the path, lateral sway, gait pitch and roll, belt mount, gyro."""

from __future__ import annotations

import numpy as np
import pytest

from carewatch.signal.types import STANDARD_GRAVITY_MPS2 as G
from carewatch.sim import motion, simulate
from carewatch.sim.motion import Gait, angular_rate, evaluate, integrate_path, mount_matrix, specific_force
from carewatch.sim.plan import Plan
from carewatch.sim.simulation import BELT, BELT_LEAN_MAX_RAD, prepare

D_M = 0.1
FS_HZ = 1000.0
STRONG = Gait(
    step_hz=1.8,
    speed_modulation=0.25,
    bounce_m=0.03,
    sway_rad=0.15,
    trunk=True,
    lateral_m=0.05,
    pitch_rad=0.08,
    roll_rad=0.1,
    bounce_phase_rad=0.4,
    sway_phase_rad=1.1,
    lateral_phase_rad=-0.7,
    pitch_phase_rad=2.0,
    roll_phase_rad=0.3,
)
"""Amplitudes exaggerated so that every coupling term is visible above the finite-difference error."""


def _rx(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([i, o, o], -1), np.stack([o, c, -s], -1), np.stack([o, s, c], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, o, s], -1), np.stack([o, i, o], -1), np.stack([-s, o, c], -1)], -2)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, i = np.cos(a), np.sin(a), np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def _rot_axis(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    u = np.stack([np.cos(axis), np.sin(axis), np.zeros_like(axis)], -1)
    k = np.zeros((len(axis), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -u[:, 2], u[:, 1], -u[:, 0]
    k = k - np.transpose(k, (0, 2, 1))
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * k @ k


def _orientation(kin, mount):
    gait = _rx(kin.trunk.roll[0]) @ _ry(kin.trunk.pitch[0])
    return _rz(kin.yaw) @ gait @ _rot_axis(kin.axis, kin.tilt) @ mount


def _busy_plan() -> Plan:
    plan = Plan()
    plan.rest(0.3)
    plan.turn(1.0, 1.2, "direct")
    plan.walk(4.0, 0.9, 1.0, "direct", lead_s=0.15, bends=((0.5, 0.8, 1.5),), stop=False)
    plan.fall(np.deg2rad(80), 0.7, 0.6, 0.6, 0.12)
    plan.rest(0.3)
    plan.stand_up(2.0)
    plan.turn(-2.0, 1.5, "direct")
    plan.walk(2.0, 0.7, 0.8, "direct", lead_s=0.15)
    plan.lie_down(1.5, 0.2, 0.4, 3.0)
    plan.rest(0.3)
    return plan


def test_trunk_forces_and_gyro_match_numerical_derivatives():
    """Sway, lateral sway, gait pitch and roll, posture and turns: force and rate consistent with the pose."""
    mount = mount_matrix(0.12, -0.08, 0.05) @ BELT
    plan = _busy_plan()
    t = np.arange(int(plan.cursor_s * FS_HZ) + 1) / FS_HZ
    kin = evaluate(plan, STRONG, t)
    assert kin.trunk is not None and np.abs(kin.trunk.lateral[0]).max() > 0.03
    force = specific_force(kin, mount, D_M)
    x, y, _ = integrate_path(kin, 1.0 / FS_HZ)
    omega = 2 * np.pi * STRONG.step_hz
    bounce = STRONG.bounce_m * plan.speed.evaluate(t)[0] / STRONG.reference_speed_mps
    z = plan.height.evaluate(t)[0] + bounce * np.sin(omega * t + STRONG.phase_rad + STRONG.bounce_phase_rad)
    rot = _orientation(kin, mount)
    for i, r in enumerate(([D_M / 2, 0, 0], [-D_M / 2, 0, 0])):
        p = np.stack([x, y, z], -1) + rot @ np.array(r)
        accel = (p[2:] - 2 * p[1:-1] + p[:-2]) * FS_HZ**2
        expected = np.einsum("nij,nj->ni", rot[1:-1], force[1:-1, i]) - np.array([0, 0, G])
        assert np.abs(accel - expected).max() < 2e-3 * np.abs(expected).max()
    # the pair's difference alone (angular acceleration and rate), against d²/dt² of R (d, 0, 0)
    arm = rot @ np.array([D_M, 0.0, 0.0])
    arm_accel = (arm[2:] - 2 * arm[1:-1] + arm[:-2]) * FS_HZ**2
    diff = np.einsum("nij,nj->ni", rot[1:-1], force[1:-1, 0] - force[1:-1, 1])
    assert np.abs(diff).max() > 0.5
    assert np.abs(arm_accel - diff).max() < 2e-3 * np.abs(diff).max()
    # gyroscope: skew(w) = dR/dt R^T in the world, the board reads W = R^T w
    spin = np.einsum("nij,nkj->nik", (rot[2:] - rot[:-2]) * FS_HZ / 2.0, rot[1:-1])
    w_world = np.stack([spin[:, 2, 1], spin[:, 0, 2], spin[:, 1, 0]], -1)
    w_board = np.einsum("nji,nj->ni", rot[1:-1], w_world)
    rate = angular_rate(kin, mount)[1:-1]
    assert np.abs(w_board - rate).max() < 1e-3 * np.abs(rate).max()


def _amplitude(signal: np.ndarray, fs: float, f0: float) -> float:
    """Amplitude of the sinusoid at ``f0`` (least squares with a linear trend)."""
    tt = np.arange(len(signal)) / fs
    basis = np.stack([np.sin(2 * np.pi * f0 * tt), np.cos(2 * np.pi * f0 * tt), np.ones_like(tt), tt], -1)
    coef = np.linalg.lstsq(basis, signal, rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]))


def _straight_walk(gait: Gait, distance_m: float = 12.0, speed_mps: float | None = None):
    speed_mps = gait.reference_speed_mps if speed_mps is None else speed_mps
    plan = Plan()
    plan.rest(1.0)
    plan.walk(distance_m, speed_mps, 1.0, "direct")
    plan.rest(1.0)
    t = np.arange(int(plan.cursor_s * 162.0)) / 162.0
    kin = evaluate(plan, gait, t)
    cruise = (t > 3.0) & (t < plan.cursor_s - 3.0)
    return t, kin, cruise


def test_trunk_yaw_sways_once_per_stride_and_the_path_does_not():
    gait = Gait.draw("steps", np.random.default_rng(4), trunk=True)
    assert np.deg2rad(2.0) <= gait.sway_rad <= np.deg2rad(5.0)
    _, kin, cruise = _straight_walk(gait)
    stride_hz = gait.step_hz / 2.0
    sway = _amplitude(kin.yaw[cruise], 162.0, stride_hz)
    assert sway == pytest.approx(gait.sway_rad, rel=0.02)  # at the reference speed, 1 m/s
    path = kin.trunk.path
    assert np.abs(path[0]).max() < 1e-12 and np.abs(path[1]).max() < 1e-12  # the path does not sway
    # the truth's heading is the trunk's yaw; the truth's path only sways sideways
    sim, classic = simulate("direct", seed=5, trunk=True), simulate("direct", seed=5, trunk=False)
    assert sim.recording.meta["trunk"] is True and "trunk" not in classic.recording.meta
    np.testing.assert_allclose(np.unwrap(sim.truth.heading_rad), np.unwrap(classic.truth.heading_rad), atol=0.1)
    # without the trunk gait the yaw sway moves the path with it (the old model, kept for the foot mount)
    legacy = Gait.draw("steps", np.random.default_rng(4), trunk=False)
    _, kin_legacy, cruise_legacy = _straight_walk(legacy)
    x, y, _ = integrate_path(kin_legacy, 1.0 / 162.0)
    tangent = np.arctan2(np.gradient(y), np.gradient(x))
    assert np.abs(tangent - kin_legacy.yaw)[cruise_legacy].max() < 1e-3


def test_lateral_sway_once_per_stride_in_the_truth_path():
    gait = Gait.draw("steps", np.random.default_rng(7), trunk=True)
    assert 0.01 <= gait.lateral_m <= 0.027
    t, kin, cruise = _straight_walk(gait)
    x, y, _ = integrate_path(kin, 1.0 / 162.0)
    stride_hz = gait.step_hz / 2.0
    assert _amplitude(y[cruise], 162.0, stride_hz) == pytest.approx(gait.lateral_m, rel=0.02)
    assert _amplitude(y[cruise], 162.0, gait.step_hz) < 0.05 * gait.lateral_m
    # the forward surge is at step rate, 0.7-1.5 cm at 1 m/s as on real trunks
    surge = x[cruise] - gait.reference_speed_mps * t[cruise]
    assert 0.007 <= _amplitude(surge, 162.0, gait.step_hz) <= 0.015
    # the truth's speed is the centre's |p'|, which the lateral sway raises a little
    speed = kin.ground_speed()
    assert (speed >= kin.speed - 1e-12).all() and (speed - kin.speed)[cruise].max() < 0.02


def test_trunk_gait_vanishes_at_rest_and_while_turning_on_the_spot():
    sim = simulate("pacing", seed=4, trunk=True)
    truth = sim.truth
    assert (truth.speed[truth.still] == 0).all()
    turns = [a for a in truth.activities if a["type"] == "turn"]
    assert len(turns) >= 3
    mid = [np.argmin(np.abs(truth.t - (a["start"] + a["end"]) / 2)) for a in turns[1:]]
    assert all(truth.speed[i] == 0 and not truth.still[i] for i in mid)  # turning on the spot before each leg
    setup = prepare("pacing", 4, 120.0, "steps", trunk=True)
    kin = evaluate(setup.plan, setup.gait, truth.t)
    stopped = kin.speed == 0
    assert stopped.any()
    for value in (kin.trunk.lateral, kin.trunk.roll, kin.trunk.pitch):
        assert np.abs(value[0][stopped]).max() == 0 and np.abs(value[1][stopped]).max() == 0


def test_trunk_amplitudes_measured_by_a_board_on_the_belt():
    """What a gyroscope and accelerometer on the belt see: the ranges measured on real lower backs."""
    gait = Gait.draw("steps", np.random.default_rng(11), trunk=True)
    _, kin, cruise = _straight_walk(gait, 14.0)
    mount = mount_matrix(0.0, 0.0, 0.0) @ BELT
    rate = angular_rate(kin, mount)[cruise]
    stride_hz, step_hz = gait.step_hz / 2.0, gait.step_hz
    yaw = np.cumsum(rate[:, 1]) / 162.0  # board y is up
    roll = np.cumsum(-rate[:, 2]) / 162.0  # the board's normal points backwards: roll about forward = -z
    pitch = np.cumsum(-rate[:, 0]) / 162.0  # board x points right: pitch about left = -x
    assert _amplitude(yaw, 162.0, stride_hz) == pytest.approx(gait.sway_rad, rel=0.05)
    assert _amplitude(roll, 162.0, stride_hz) == pytest.approx(gait.roll_rad, rel=0.05)
    assert _amplitude(pitch, 162.0, step_hz) == pytest.approx(gait.pitch_rad, rel=0.05)
    force = specific_force(kin, mount, 0.0, 1)[cruise, 0]
    vertical = _amplitude(force[:, 1], 162.0, step_hz) / (2 * np.pi * step_hz) ** 2
    # The inverted pendulum's rise at the reference speed (1 m/s), half of it each way.
    half_step = gait.reference_speed_mps / (2 * gait.step_correction * gait.step_hz)
    rise = gait.leg_length_m - np.sqrt(gait.leg_length_m**2 - half_step**2)
    assert vertical == pytest.approx(rise / 2, rel=0.1)
    assert motion.TRUNK_BOUNCE_M[0] <= rise / 2 <= motion.TRUNK_BOUNCE_M[1]  # measured on real lower backs


def test_draw_keeps_the_classic_gait_of_a_seed_and_follows_the_default(monkeypatch):
    classic = Gait.draw("steps", np.random.default_rng(3), trunk=False)
    trunk = Gait.draw("steps", np.random.default_rng(3), trunk=True)
    assert (classic.step_hz, classic.phase_rad) == (trunk.step_hz, trunk.phase_rad)
    assert trunk.speed_modulation < classic.speed_modulation  # a real trunk surges 0.7-1.5 cm, not 1.4-2.1
    assert not classic.trunk and trunk.trunk and trunk.lateral_m > 0 and trunk.roll_rad > 0
    assert Gait.draw("smooth", np.random.default_rng(3), trunk=True) == Gait()
    monkeypatch.setattr(motion, "TRUNK_GAIT", True)
    assert Gait.draw("steps", np.random.default_rng(3)).trunk
    monkeypatch.setattr(motion, "TRUNK_GAIT", False)
    assert not Gait.draw("steps", np.random.default_rng(3)).trunk


def test_belt_board_stands_upright_its_normal_horizontal():
    leans = []
    for seed in range(12):
        sim = simulate("none", seed=seed, ideal=True, wear="belt", duration_s=5.0)
        cal = sim.calibration
        f = ((sim.recording.samples.reshape(-1, 6) - cal.zero_counts) / cal.counts_per_mps2)[:, :3].mean(0)
        assert np.linalg.norm(f) == pytest.approx(G, rel=0.01)
        up = f / np.linalg.norm(f)
        leans.append(np.degrees(np.arccos(up[1])))  # gravity's reaction along board y (up)
        assert abs(up[0]) < np.sin(np.deg2rad(6.0))  # the sensors lie across the back, level
        assert sim.recording.meta["wear"] == "belt"
    assert max(leans) <= np.degrees(BELT_LEAN_MAX_RAD) + 6.0 and max(leans) > 15.0
    flat = simulate("none", seed=0, ideal=True, duration_s=5.0)
    f = ((flat.recording.samples.reshape(-1, 6) - flat.calibration.zero_counts) / flat.calibration.counts_per_mps2)[
        :, :3
    ].mean(0)
    assert f[2] > 0.95 * G  # the flat board's normal is vertical


def test_belt_pair_sees_the_yaw_in_the_normal_component_of_its_difference():
    setup = prepare("pacing", 2, 60.0, "steps", trunk=True, wear="belt", mount_yaw_rad=0.0)
    t = np.arange(int(60.0 * 162.0)) / 162.0
    kin = evaluate(setup.plan, setup.gait, t)
    force = specific_force(kin, setup.mount, D_M)
    rate = angular_rate(kin, setup.mount)
    accel = np.gradient(rate, 1 / 162.0, axis=0)
    diff = force[:, 0] - force[:, 1]
    # r = (d/2, 0, 0): the difference is d (A x e_x + W x (W x e_x)); its z part is d (W_x W_z - A_y)
    np.testing.assert_allclose(diff[:, 2], D_M * (rate[:, 0] * rate[:, 2] - accel[:, 1]), atol=0.02)
    assert np.abs(diff[:, 2]).max() > 0.2


@pytest.mark.parametrize("wear", ["flat", "belt"])
def test_imu_board_in_clothing_reads_the_trunk_rate(wear):
    sim = simulate("pacing", seed=3, board="imu", mount="body", trunk=True, wear=wear)
    assert sim.board == "imu" and sim.calibration.mount == "body"
    assert sim.recording.sampling_hz == 104.0 and sim.counts is not None and sim.counts.shape[1] == 6
    setup = prepare("pacing", 3, 120.0, "steps", trunk=True, wear=wear)
    kin = evaluate(setup.plan, setup.gait, sim.recording.t)
    expected = angular_rate(kin, setup.mount)
    gyro = sim.recording.gyro_radps
    assert np.abs(gyro - expected).mean() < 0.05
    # the turns on the spot integrate to the truth's heading change about gravity
    up = specific_force(kin, setup.mount, 0.0, 1)[~kin.moving, 0].mean(0)
    up /= np.linalg.norm(up)
    yaw = np.cumsum(expected @ up) / 104.0
    heading = np.unwrap(sim.truth.heading_rad)
    assert np.abs((yaw - yaw[0]) - (heading - heading[0])).max() < np.deg2rad(2.0)
