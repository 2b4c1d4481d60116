"""The body mount's trunk corrections: the gyroscope on a clothing board, tilt carried between rests,
the lever arm at turns, the steady-walk tilt residual and the upright belt board's beta."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from carewatch.signal.gravity import gyro_gravity
from carewatch.signal.pipeline import _level_correction
from carewatch.signal.rotation import angular_acceleration
from carewatch.signal.stillness import StillnessDetector
from carewatch.signal.trunk import SteadyWalkBias, StepSpeed, lever_arm_force
from carewatch.signal.types import STANDARD_GRAVITY_MPS2

FS = 20.0


def _turning_board(n: int, rate_radps: np.ndarray) -> Rotation:
    """World-from-board attitudes of a board turning at ``rate_radps`` (n, 3) in its own frame."""
    steps = Rotation.from_rotvec(rate_radps / FS)
    attitude = [Rotation.identity()]
    for k in range(n - 1):
        attitude.append(attitude[-1] * steps[k])
    return Rotation.concatenate(attitude)


def test_gyro_gravity_follows_a_lean_through_a_u_turn():
    """A trunk leans 5° forward, turns 180° about the vertical and straightens: the carried gravity follows."""
    n = int(20 * FS)
    t = np.arange(n) / FS
    pitch_rate = np.where((t > 3) & (t < 4), np.deg2rad(5.0), 0.0) - np.where((t > 16) & (t < 17), np.deg2rad(5.0), 0.0)
    world_rate = np.zeros((n, 3))
    world_rate[:, 2] = np.where((t > 9) & (t < 11), np.pi / 2, 0.0)
    # Build the attitude from a body-frame pitch and a world-frame yaw.
    attitude = [Rotation.identity()]
    for k in range(n - 1):
        yaw = Rotation.from_rotvec(world_rate[k] / FS)
        pitch = Rotation.from_rotvec([0.0, pitch_rate[k] / FS, 0.0])
        attitude.append(yaw * attitude[-1] * pitch)
    attitude = Rotation.concatenate(attitude)
    true_gravity = attitude.inv().apply([0.0, 0.0, STANDARD_GRAVITY_MPS2])
    rate = np.vstack([(attitude[k].inv() * attitude[k + 1]).as_rotvec() * FS for k in range(n - 1)] + [np.zeros(3)])
    rests = np.array([[0, int(2 * FS)], [int(18 * FS), n]])
    first = np.broadcast_to(true_gravity[0], (n, 3)).copy()
    carried = gyro_gravity(first, rate, rests, FS)
    error_deg = np.degrees(
        np.arccos(np.clip(np.einsum("ij,ij->i", carried, true_gravity) / STANDARD_GRAVITY_MPS2**2, -1, 1))
    )
    assert error_deg.max() < 0.5, error_deg.max()
    assert np.degrees(np.arccos(first[int(12 * FS)] @ true_gravity[int(12 * FS)] / STANDARD_GRAVITY_MPS2**2)) > 4.5


def test_lever_arm_of_a_belt_board_is_found_and_removed():
    rng = np.random.default_rng(3)
    n = int(10 * FS)
    t = np.arange(n) / FS
    rate = np.zeros((n, 3))
    rate[:, 2] = 2.0 * np.exp(-(((t - 5.0) / 0.6) ** 2))  # a U-turn about the vertical
    rate[:, :2] = 0.2 * rng.standard_normal((n, 2))
    lever = np.array([0.0, -0.15, 0.02])
    alpha = np.gradient(rate, 1.0 / FS, axis=0)
    reading = np.cross(alpha, lever) + np.cross(rate, np.cross(rate, lever))
    body = 0.05 * rng.standard_normal((n, 3))
    removed = lever_arm_force(reading + body, rate, FS)
    assert np.abs(reading + body - removed).max() < 0.2
    assert np.abs(reading).max() > 0.5


def test_steady_walk_bias_keeps_the_start_and_removes_a_tilt_ramp():
    """A walk at 1 m/s read with a 1° tilt error for 11 s of steady walking: speed stays 1 m/s, not 1 + 0.17 t."""
    n = int(30 * FS)
    t = np.arange(n) / FS
    true_acc = np.where((t > 2) & (t < 3), 1.0, 0.0) - np.where((t > 26) & (t < 27), 1.0, 0.0)
    tilt = np.where((t > 9) & (t < 20), np.deg2rad(1.0) * STANDARD_GRAVITY_MPS2, 0.0)
    rests = np.array([[0, int(2 * FS)], [int(27.5 * FS), n]])
    steady = SteadyWalkBias().estimate(true_acc + tilt, rests, FS)
    speed = np.cumsum(steady.forward_mps2_) / FS
    walking = (t > 8) & (t < 22)
    # A step in tilt lags by the averaging window; uncorrected, the error would reach 1.9 m/s.
    assert np.abs(speed[walking] - 1.0).max() < 0.15
    assert steady.clock_ is not None and steady.steady_[walking].all()
    nothing = SteadyWalkBias().estimate(true_acc, np.zeros((0, 2), dtype=int), FS)
    assert nothing.clock_ is None


def test_a_rest_cut_short_by_the_recordings_end_is_a_rest():
    """0.8 s of stillness at the end is a rest; the same 0.8 s between two walks is blurred on both sides."""
    n, still = int(12 * FS), int(0.8 * FS)
    acc = np.tile([0.0, 0.0, STANDARD_GRAVITY_MPS2], (n, 1))
    acc[: n - still, 0] += np.sin(np.arange(n - still) * 2.0)
    assert StillnessDetector().detect(acc, FS).constant_velocity_[-still // 2 :].all()
    between = np.vstack([acc, acc[: n - still]])
    assert not StillnessDetector().detect(between, FS).constant_velocity_[n - still : n].any()


def test_gyro_tells_rotation_for_the_stillness_detector():
    n = int(10 * FS)
    acc = np.tile([0.0, 0.0, STANDARD_GRAVITY_MPS2], (n, 1))
    gyro = np.tile([0.01, -0.02, 0.005], (n, 1))  # the offset
    gyro[int(4 * FS) : int(6 * FS), 2] += 1.5  # a turn on the spot
    detector = StillnessDetector().detect(acc, FS, gyro_radps=gyro)
    assert detector.constant_velocity_.all()
    assert not detector.no_rotation_[int(4.5 * FS) : int(5.5 * FS)].any()
    assert detector.no_rotation_[: int(3 * FS)].all()


@pytest.mark.parametrize("tilt_deg", [0.0, 30.0, 80.0])
def test_beta_on_a_board_tilted_about_its_pair(tilt_deg):
    """A turn about the vertical moves the sensors apart along ``u × x``, flat or upright on a belt; roll does not."""
    d, beta = 0.1, 2.0
    tilt = np.deg2rad(tilt_deg)
    up = np.array([[0.0, np.sin(tilt), np.cos(tilt)]])
    tangential = beta * d * np.cross(up[0], [1.0, 0.0, 0.0])
    roll = 3.0 * d * up[0]  # a roll of the trunk about its forward axis moves them along the vertical
    assert angular_acceleration((tangential + roll)[None], up, d)[0] == pytest.approx(beta, rel=1e-9)


def test_the_level_frame_of_an_upright_belt_board_uses_a_horizontal_axis():
    """A board clipped upright (x near vertical) keeps a level frame that does not swing with the trunk's sway."""
    from carewatch.signal.gravity import horizontal_reference_axis, level_frame_components

    rng = np.random.default_rng(5)
    n = 400
    sway = np.deg2rad(3.0) * rng.standard_normal((n, 2))
    up = np.column_stack([np.ones(n), sway[:, 0], sway[:, 1]])
    gravity = STANDARD_GRAVITY_MPS2 * up / np.linalg.norm(up, axis=1, keepdims=True)
    assert horizontal_reference_axis(gravity) in (1, 2)
    assert horizontal_reference_axis(np.tile([0.0, 0.0, STANDARD_GRAVITY_MPS2], (n, 1))) == 0
    forward = np.tile([0.0, 0.0, 1.0], (n, 1))  # 1 m/s² along the board's z, horizontal
    swinging, _ = level_frame_components(forward, gravity)
    steady, _ = level_frame_components(forward, gravity, reference_axis=horizontal_reference_axis(gravity))
    assert np.std(np.arctan2(swinging[:, 1], swinging[:, 0])) > 0.5
    assert np.std(np.arctan2(steady[:, 1], steady[:, 0])) < 0.1


def test_steps_are_a_series_and_a_stop_next_to_them_is_a_rest():
    from carewatch.signal.trunk import stepping, stops_after_steps

    t = np.arange(int(30 * FS)) / FS
    walking = (t > 5) & (t < 15)
    surge = np.where(walking, 1.2 * np.sin(2 * np.pi * 1.8 * t), 0.0)
    jolt = np.where((t > 20) & (t < 20.8), 1.5, 0.0)  # one abrupt start, no gait
    horizontal = np.column_stack([surge + jolt, np.zeros_like(t)])
    steps = stepping(horizontal, FS)
    assert steps[(t > 6) & (t < 14)].all()
    assert not steps[(t > 18) & (t < 23)].any()
    candidates = np.array([[0, int(4.8 * FS)], [int(15.3 * FS), int(19 * FS)], [int(22 * FS), len(t)]])
    assert stops_after_steps(candidates, steps, FS).tolist() == [True, True, False]


def test_a_swaying_walk_turned_on_the_spot_keeps_its_heading():
    """Walk, stop, turn 180° on the spot, walk back, with the trunk swaying sideways 2 cm once per stride.

    The walking constraint ``a_lat / v`` reads the sway as up to 1 rad/s of turning at any one
    sample; only its mean over strides is right.
    """
    from carewatch.signal.rotation import FusedYawRate

    rng = np.random.default_rng(11)
    t = np.arange(int(30 * FS)) / FS
    leg1, leg2 = (t > 2) & (t < 12), (t > 16) & (t < 26)
    speed = 0.8 * (np.clip((t - 2) / 1.0, 0, 1) * np.clip((12 - t) / 1.0, 0, 1) * leg1)
    speed += 0.8 * (np.clip((t - 16) / 1.0, 0, 1) * np.clip((26 - t) / 1.0, 0, 1) * leg2)
    sway_mps2 = (2 * np.pi * 0.9) ** 2 * 0.02 * np.sin(2 * np.pi * 0.9 * t) * (speed > 0.05)
    turn = (t > 13) & (t < 15)
    omega = np.where(turn, np.pi / 2.0 * (1 - np.cos(np.pi * (t - 13))), 0.0)  # 180° in 2 s
    beta = np.gradient(omega, 1.0 / FS) + 0.3 * rng.standard_normal(len(t))
    resting = (speed < 0.05) & ~turn
    estimate = FusedYawRate().estimate(sway_mps2 + omega * speed, speed, resting, FS, beta)
    heading_deg = np.degrees(np.cumsum(estimate.omega_radps_) / FS)
    swing = np.degrees(np.cumsum(omega) / FS)
    assert abs((heading_deg[-1] - heading_deg[0]) - (swing[-1] - swing[0])) < 10.0
    assert np.abs(heading_deg - swing)[leg1 | leg2].max() < 15.0


def test_the_step_speed_inverts_the_inverted_pendulum():
    """A trunk that rises and falls as a pendulum over a 0.9 m leg at each step: the speed back, the first and last steps left out."""
    from carewatch.signal.trunk import StepSpeed

    t = np.arange(int(20 * FS)) / FS
    walking = (t > 2) & (t < 18)
    step_hz, leg_m = 1.8, 0.9
    for speed_mps in (0.5, 1.0):
        half = speed_mps / (2 * 1.25 * step_hz)
        rise = leg_m - np.sqrt(leg_m**2 - half**2)
        height = np.where(walking, 0.5 * rise * np.sin(2 * np.pi * step_hz * t), 0.0)
        vertical = -((2 * np.pi * step_hz) ** 2) * height
        steps = StepSpeed(leg_length_m=leg_m).estimate(vertical, walking, FS)
        assert np.median(steps.speed_mps_[steps.valid_]) == pytest.approx(speed_mps, rel=0.03)
        assert steps.step_s_ == pytest.approx(1 / step_hz, rel=0.05)
        assert not steps.valid_[t < 2.6].any() and not steps.valid_[t > 17.4].any()
    quiet = StepSpeed().estimate(0.02 * np.random.default_rng(1).standard_normal(len(t)), walking, FS)
    assert quiet.steps_ == 0  # sensor noise and sway are not steps


def _steps_at(speed_mps: np.ndarray, valid: np.ndarray, step_s: float = 0.55) -> StepSpeed:
    steps = StepSpeed()
    steps.speed_mps_, steps.valid_, steps.steps_, steps.step_s_ = speed_mps, valid, int(valid.sum()), step_s
    return steps


@pytest.mark.parametrize("integrated_scale", [0.5, 2.0])
def test_the_steps_set_the_level_of_a_drifting_walk_and_leave_a_steady_one(integrated_scale):
    """Step speed 1 m/s over a 20 s walk between rests.  An integration that drifts (a tilt the pair cannot
    see: from 0.2 to 2 m/s) takes the steps' level however far off it is; one that stays a steady
    ``integrated_scale`` times the steps (a trunk bouncing unlike a pendulum) keeps its own."""
    fs = 20.0
    t = np.arange(int(30 * fs)) / fs
    walking = (t > 5) & (t < 25)
    rest = ~walking
    steps = _steps_at(np.where(walking, 1.0, 0.0), walking)
    drifting = np.where(walking, 0.2 + 1.8 * (t - 5) / 20, 0.0) * integrated_scale
    corrected = drifting + _level_correction(drifting, steps, rest, fs)
    middle = (t > 7) & (t < 23)
    assert np.allclose(corrected[middle], 1.0, atol=0.1)
    steady = np.where(walking, integrated_scale, 0.0)
    kept = steady + _level_correction(steady, steps, rest, fs)
    assert np.allclose(kept[middle], integrated_scale, atol=0.05)
