"""Rigid-body kinematics of the board and the specific force at its sensors.

The board orientation is ``R(t) = Rz(psi) @ Ru(theta) @ M``: body yaw ψ, a
posture rotation by θ about the horizontal body axis ``u = (cos b, sin b, 0)``
of the heading frame, and the fixed mounting rotation ``M``.  In the heading
frame (``Rz(psi)^T``) the board centre's specific force, angular velocity and
angular acceleration are simply::

    F_h = (dv/dt, v dpsi/dt, d2z/dt2 + g)
    w_h = (dtheta/dt u_x, dtheta/dt u_y, dpsi/dt)
    a_h = (d2theta/dt2 u + dtheta/dt dpsi/dt (z x u), d2psi/dt2)

and sensor ``i`` at ``r_i`` (board frame) reads
``f_i = R^T(p'' - g) + A x r_i + W x (W x r_i)`` with ``W = R^T w``,
``A = R^T alpha`` in board axes (the misalignment of sensor 2 is applied by
the ADC model).  All derivatives are analytic.

The *trunk* gait (:attr:`Gait.trunk`, measured on real lower backs, see
:data:`TRUNK_GAIT`) separates the trunk from its path: the person walks along
the planned direction φ while the trunk yaws ``ψ = φ + δ`` with a sway δ once
per stride, the position sways sideways by ``l`` once per stride
(``p = p_path + l n(φ)``, ``n = (-sin φ, cos φ)``), and the trunk pitches once
per step and rolls once per stride, ``R = Rz(ψ) @ G @ Ru(θ) @ M`` with
``G = Rx(ρ) @ Ry(β)`` in the heading frame.  Then, with
``A_e = v' - 2 l' φ' - l φ''`` and ``A_n = v φ' + l'' - l φ'^2`` (the path
and sway acceleration along and across the path)::

    F_h = (A_e cos δ + A_n sin δ, -A_e sin δ + A_n cos δ, d2z/dt2 + g)
    w_h = dpsi/dt z + w_G + G dtheta/dt u
    a_h = d2psi/dt2 z + a_G + G d2theta/dt2 u + w_G x (G dtheta/dt u) + dpsi/dt z x (w_h - dpsi/dt z)

where ``w_G = (ρ', β' cos ρ, β' sin ρ)`` and ``a_G`` its derivative.  The
gyroscope of an IMU board reads ``W = R^T w`` (:func:`angular_rate`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.sim.plan import Plan

TRUNK_GAIT = os.environ.get("CAREWATCH_SIM_TRUNK", "0") == "1"
"""Default of :meth:`Gait.draw`'s ``trunk``: the trunk sways relative to its path (see :class:`Gait`).

Off (the classic gait) unless ``CAREWATCH_SIM_TRUNK=1``: with it on, pipeline tests of the quick suite fail
(pipeline bugs a real trunk shows; ``CAREWATCH_SIM_TRUNK=1 ./scripts/test.sh --fast`` lists them).  Flip it
to on when the pipeline handles a real trunk.
"""

# Measured on the lower-back IMU of the real uturn walks (92 straight legs of 8 subjects, strapdown
# integration, amplitudes of the fundamental; p10-p90 [median]): trunk yaw at stride rate 1.0-5.4° [3.3°],
# lateral position at stride rate 1.0-2.7 cm [1.7], vertical at step rate 1.0-2.3 cm [1.6] (2-4.6 cm peak
# to peak), forward surge 0.7-1.5 cm [1.1], pitch at step rate 0.3-1.7° [0.9], roll at stride rate
# 1.0-3.3° [2.3]; walking 0.83-1.21 m/s at 1.57-2.07 steps/s.  Phases (mean, resultant length): yaw lags the
# lateral position by 116° (0.65), roll follows it by -11° (0.78), the forward surge leads the vertical
# position by 112° (0.85), pitch (forward) lags it by 46° (0.57).
WALKER_HEIGHT_M = (1.60, 1.80)
"""Body heights of the simulated walkers, m."""
LEG_PER_HEIGHT = 0.53
"""Leg (hip-joint height) over body height (anthropometry)."""
TRUNK_REFERENCE_SPEED_MPS = 1.0
"""The trunk amplitudes below are at this speed (the measured legs' median); they scale with the speed."""
TRUNK_SURGE_M = (0.007, 0.015)
TRUNK_YAW_RAD = (float(np.deg2rad(2.0)), float(np.deg2rad(5.0)))
TRUNK_LATERAL_M = (0.01, 0.027)
TRUNK_BOUNCE_M = (0.01, 0.023)
TRUNK_PITCH_RAD = (float(np.deg2rad(0.3)), float(np.deg2rad(1.7)))
TRUNK_ROLL_RAD = (float(np.deg2rad(1.0)), float(np.deg2rad(3.3)))
TRUNK_PHASE_JITTER_RAD = float(np.deg2rad(30.0))
# The walking posture differs from the standing one (the same lower backs, gyroscope-carried attitude over
# the first leg against the rest before it; |change| median [p90]): roll 0.86° [2.4°], a normal draw with a
# spread of 1.3°.  (Pitch changes too, 1.9° [4.2°]; not modelled yet, see docs/benchmarks.md.)
TRUNK_WALK_ROLL_SD_RAD = float(np.deg2rad(1.3))
YAW_LAGS_LATERAL_RAD = float(np.deg2rad(116.0))
ROLL_LAGS_LATERAL_RAD = float(np.deg2rad(11.0))
VERTICAL_LAGS_SURGE_RAD = float(np.deg2rad(112.0))
PITCH_LAGS_VERTICAL_RAD = float(np.deg2rad(46.0))


@dataclass(frozen=True)
class Gait:
    """Walking style on top of the planned speed and heading.

    Amplitudes scale with the planned speed relative to
    ``reference_speed_mps`` so they vanish when the person stops.  Waves:
    the speed ``v (1 + speed_modulation sin w)`` with ``w = 2 pi step_hz t +
    phase_rad`` (a forward surge once per step), the bounce
    ``bounce_m sin(w + bounce_phase_rad)``; without ``trunk`` the yaw ψ
    that the path follows sways by ``sway_rad sin(w / 2)``.

    With ``leg_length_m`` the bounce is the inverted pendulum's instead (the
    walker vaults over the stance leg at every step): it rises and falls by
    ``h = L - sqrt(L² - (s / 2c)²)`` for a step ``s = v / step_hz`` and
    Zijlstra & Hof's correction ``c`` = ``step_correction``, so the bounce
    grows with the square of the speed as a real trunk's does (1.4 cm at
    1 m/s and 1.8 steps/s for a 1.70 m adult, inside the 1.0-2.3 cm
    measured on the uturn lower backs).

    With ``trunk`` (a real trunk) the path keeps the planned direction φ and
    the trunk sways relative to it: yaw ``ψ = φ + sway_rad sin(w / 2 +
    sway_phase_rad)``, position ``lateral_m sin(w / 2 + lateral_phase_rad)``
    across the path, roll ``roll_rad sin(w / 2 + roll_phase_rad)`` about the
    trunk's forward axis and pitch ``pitch_rad sin(w + pitch_phase_rad)``
    about its lateral axis.  While walking the trunk also holds a roll of
    its own, ``walk_roll_rad`` away from the standing posture, in
    proportion to the speed: a one-degree roll puts
    0.17 m/s² of gravity across the path, which an accelerometer pair cannot
    tell from a turn.
    """

    step_hz: float = 1.8
    speed_modulation: float = 0.0
    bounce_m: float = 0.0
    sway_rad: float = 0.0
    phase_rad: float = 0.0
    reference_speed_mps: float = 0.8
    trunk: bool = False
    lateral_m: float = 0.0
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    bounce_phase_rad: float = 0.0
    sway_phase_rad: float = 0.0
    lateral_phase_rad: float = 0.0
    pitch_phase_rad: float = 0.0
    roll_phase_rad: float = 0.0
    leg_length_m: float = 0.0
    step_correction: float = 1.25
    walk_roll_rad: float = 0.0

    @classmethod
    def draw(cls, kind: str, rng: np.random.Generator, *, trunk: bool | None = None) -> Gait:
        """``smooth``: constant cruise; ``steps``: ±20–30 % speed at 1.6–2 Hz.

        ``trunk`` (default :data:`TRUNK_GAIT`): the ``steps`` gait of a real
        trunk, drawn from the ranges measured on real lower backs (the
        ``TRUNK_*`` constants, amplitudes at 1 m/s: a surge of 0.7–1.5 cm,
        i.e. ±7–17 % speed) after the classic draws, so the step rate and
        phase of a seed are those of its classic gait.
        """
        if kind == "smooth":
            return cls()
        gait = cls(
            step_hz=float(rng.uniform(1.6, 2.0)),
            speed_modulation=float(rng.uniform(0.2, 0.3)),
            leg_length_m=LEG_PER_HEIGHT * float(rng.uniform(*WALKER_HEIGHT_M)),
            sway_rad=float(rng.uniform(0.03, 0.06)),
            phase_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        )
        if not (TRUNK_GAIT if trunk is None else trunk):
            return gait
        lateral_phase = float(rng.uniform(0.0, 2.0 * np.pi))
        # The surge -(v m / omega) cos(w) has phase -pi/2; the vertical lags it.
        bounce_phase = -np.pi / 2.0 - VERTICAL_LAGS_SURGE_RAD

        def jitter() -> float:
            return float(rng.uniform(-TRUNK_PHASE_JITTER_RAD, TRUNK_PHASE_JITTER_RAD))

        omega = 2.0 * np.pi * gait.step_hz
        return replace(
            gait,
            trunk=True,
            reference_speed_mps=TRUNK_REFERENCE_SPEED_MPS,
            speed_modulation=float(rng.uniform(*TRUNK_SURGE_M) * omega / TRUNK_REFERENCE_SPEED_MPS),
            sway_rad=float(rng.uniform(*TRUNK_YAW_RAD)),
            lateral_m=float(rng.uniform(*TRUNK_LATERAL_M)),
            pitch_rad=float(rng.uniform(*TRUNK_PITCH_RAD)),
            roll_rad=float(rng.uniform(*TRUNK_ROLL_RAD)),
            lateral_phase_rad=lateral_phase,
            sway_phase_rad=lateral_phase - YAW_LAGS_LATERAL_RAD + jitter(),
            roll_phase_rad=lateral_phase - ROLL_LAGS_LATERAL_RAD + jitter(),
            bounce_phase_rad=float(bounce_phase + jitter()),
            pitch_phase_rad=float(bounce_phase - PITCH_LAGS_VERTICAL_RAD + jitter()),
            walk_roll_rad=float(rng.normal(0.0, TRUNK_WALK_ROLL_SD_RAD)),
        )


@dataclass
class Trunk:
    """What a real trunk adds (:attr:`Gait.trunk`): path direction, lateral sway, gait pitch and roll.

    Each is a ``(value, rate, acceleration)`` triple of arrays.

    Attributes
    ----------
    path : tuple of numpy.ndarray
        Direction φ of the walking path in rad (the trunk yaw is ``Kinematics.yaw``).
    lateral : tuple of numpy.ndarray
        Sideways position of the board centre relative to the path, m (left positive).
    roll, pitch : tuple of numpy.ndarray
        Trunk roll ρ about its forward axis and pitch β about its lateral axis, rad.
    """

    path: tuple[np.ndarray, np.ndarray, np.ndarray]
    lateral: tuple[np.ndarray, np.ndarray, np.ndarray]
    roll: tuple[np.ndarray, np.ndarray, np.ndarray]
    pitch: tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass
class Kinematics:
    """Board-centre motion at given times.

    Attributes
    ----------
    speed, speed_rate : numpy.ndarray
        Horizontal walking speed (m/s) and its derivative (m/s²).
    yaw, yaw_rate, yaw_accel : numpy.ndarray
        Body yaw ψ (rad), dψ/dt (rad/s), d²ψ/dt² (rad/s²).
    vertical_accel : numpy.ndarray
        d²z/dt² of the board centre (m/s²).
    tilt, tilt_rate, tilt_accel : numpy.ndarray
        Posture angle θ (rad) and its derivatives (rad/s, rad/s²).
    axis : numpy.ndarray
        Direction of the posture axis in the heading frame (rad).
    moving : numpy.ndarray
        True where the board translates or rotates.
    trunk : Trunk or None
        A real trunk's sway relative to its path (None: the trunk follows the path).
    """

    speed: np.ndarray
    speed_rate: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_accel: np.ndarray
    vertical_accel: np.ndarray
    tilt: np.ndarray
    tilt_rate: np.ndarray
    tilt_accel: np.ndarray
    axis: np.ndarray
    moving: np.ndarray
    trunk: Trunk | None = None

    def ground_speed(self) -> np.ndarray:
        """Horizontal speed of the board centre, m/s (with a trunk's lateral sway: ``|p'|``)."""
        if self.trunk is None:
            return self.speed
        (_, path_rate, _), (lat, lat_rate, _) = self.trunk.path, self.trunk.lateral
        return np.hypot(self.speed - lat * path_rate, lat_rate)


def _modulated(
    base: tuple[np.ndarray, ...], amplitude: float, wave_rad: np.ndarray, omega: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``amplitude * base * sin(wave)`` and its two derivatives."""
    b, b1, b2 = base
    s, c = np.sin(wave_rad), np.cos(wave_rad)
    return (
        amplitude * b * s,
        amplitude * (b1 * s + b * omega * c),
        amplitude * (b2 * s + 2.0 * b1 * omega * c - b * omega**2 * s),
    )


def _plus(
    wave: tuple[np.ndarray, ...], base: tuple[np.ndarray, ...], scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``wave + scale * base``, value and both derivatives (a posture held in proportion to the speed)."""
    return wave[0] + scale * base[0], wave[1] + scale * base[1], wave[2] + scale * base[2]


def _pendulum_rise(
    speed: tuple[np.ndarray, ...], leg_length_m: float, correction_step_hz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inverted pendulum's rise per step ``h = L - sqrt(L² - u²)``, ``u = v / (2 c f)``, and its two derivatives.

    ``correction_step_hz`` is ``c f`` (the correction times the step rate), so
    ``2 u`` is the pendulum's step at speed ``v``.
    """
    v, v1, v2 = speed
    scale = 1.0 / (2.0 * correction_step_hz)
    u = np.minimum(np.abs(v) * scale, 0.99 * leg_length_m)
    u1, u2 = np.sign(v) * v1 * scale, np.sign(v) * v2 * scale
    root = np.sqrt(leg_length_m**2 - u**2)
    h_u = u / root
    h_uu = leg_length_m**2 / root**3
    return leg_length_m - root, h_u * u1, h_uu * u1**2 + h_u * u2


def evaluate(plan: Plan, gait: Gait, t_s: np.ndarray) -> Kinematics:
    """Evaluate a plan with a gait.

    Parameters
    ----------
    plan : Plan
        The movement plan.
    gait : Gait
        Step modulation, bounce and sway on top of the plan.
    t_s : numpy.ndarray
        Ascending times in s.

    Returns
    -------
    Kinematics
        Analytic motion of the board centre at ``t_s``.
    """
    base = plan.speed.evaluate(t_s)
    yaw, yaw_rate, yaw_accel = plan.yaw.evaluate(t_s)
    _, height_rate, height_accel = plan.height.evaluate(t_s)
    tilt = plan.tilt.evaluate(t_s)
    moving = (np.abs(base[0]) > 1e-9) | (base[1] != 0) | (yaw_rate != 0) | (tilt[1] != 0) | (height_rate != 0)
    omega = 2.0 * np.pi * gait.step_hz
    wave = omega * t_s + gait.phase_rad
    ref = gait.reference_speed_mps
    speed, speed_rate = base[0], base[1]
    if gait.speed_modulation:
        speed_rate = base[1] * (1.0 + gait.speed_modulation * np.sin(wave)) + (
            base[0] * gait.speed_modulation * omega * np.cos(wave)
        )
        speed = base[0] * (1.0 + gait.speed_modulation * np.sin(wave))
    trunk = None
    if gait.trunk:
        path = (yaw, yaw_rate, yaw_accel)
        sway = _modulated(base, gait.sway_rad / ref, wave / 2.0 + gait.sway_phase_rad, omega / 2.0)
        yaw, yaw_rate, yaw_accel = yaw + sway[0], yaw_rate + sway[1], yaw_accel + sway[2]
        roll = _modulated(base, gait.roll_rad / ref, wave / 2.0 + gait.roll_phase_rad, omega / 2.0)
        trunk = Trunk(
            path=path,
            lateral=_modulated(base, gait.lateral_m / ref, wave / 2.0 + gait.lateral_phase_rad, omega / 2.0),
            roll=_plus(roll, base, gait.walk_roll_rad / ref),
            pitch=_modulated(base, gait.pitch_rad / ref, wave + gait.pitch_phase_rad, omega),
        )
    elif gait.sway_rad:
        sway = _modulated(base, gait.sway_rad / ref, wave / 2.0, omega / 2.0)
        yaw, yaw_rate, yaw_accel = yaw + sway[0], yaw_rate + sway[1], yaw_accel + sway[2]
    if gait.leg_length_m:
        rise = _pendulum_rise(base, gait.leg_length_m, gait.step_correction * gait.step_hz)
        height_accel = height_accel + _modulated(rise, 0.5, wave + gait.bounce_phase_rad, omega)[2]
    elif gait.bounce_m:
        height_accel = height_accel + _modulated(base, gait.bounce_m / ref, wave + gait.bounce_phase_rad, omega)[2]
    return Kinematics(
        speed=speed,
        speed_rate=speed_rate,
        yaw=yaw,
        yaw_rate=yaw_rate,
        yaw_accel=yaw_accel,
        vertical_accel=height_accel,
        tilt=tilt[0],
        tilt_rate=tilt[1],
        tilt_accel=tilt[2],
        axis=plan.axis_at(t_s),
        moving=moving,
        trunk=trunk,
    )


def mount_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float = 0.0) -> np.ndarray:
    """Mounting rotation ``M = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (board → body)."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _to_board(
    vectors: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...], kin: Kinematics, mount: np.ndarray
) -> list[np.ndarray]:
    """Apply ``M^T Ru(theta)^T`` to heading-frame vectors given as (x, y, z) components.

    ``Ru(theta)^T`` rotates by ``-theta`` about ``u`` (Rodrigues' formula,
    written out per component because ``u_z = 0``).

    Returns
    -------
    list of numpy.ndarray
        One (n, 3) array in board axes per input vector.
    """
    u_x, u_y = np.cos(kin.axis), np.sin(kin.axis)
    c, s = np.cos(kin.tilt), -np.sin(kin.tilt)
    out = []
    for v_x, v_y, v_z in vectors:
        along = (u_x * v_x + u_y * v_y) * (1.0 - c)
        rotated = (
            v_x * c + u_y * v_z * s + u_x * along,
            v_y * c - u_x * v_z * s + u_y * along,
            v_z * c + (u_x * v_y - u_y * v_x) * s,
        )
        board = np.empty((len(v_x), 3))
        for j in range(3):
            board[:, j] = rotated[0] * mount[0, j] + rotated[1] * mount[1, j] + rotated[2] * mount[2, j]
        out.append(board)
    return out


Vectors = tuple[np.ndarray, np.ndarray, np.ndarray]


def _heading_vectors(kin: Kinematics) -> tuple[Vectors, Vectors, Vectors]:
    """Specific force, angular velocity and acceleration of the board centre in the heading frame."""
    u_x, u_y = np.cos(kin.axis), np.sin(kin.axis)
    if kin.trunk is None:
        force_h = (kin.speed_rate, kin.speed * kin.yaw_rate, kin.vertical_accel + STANDARD_GRAVITY_MPS2)
        omega_h = (kin.tilt_rate * u_x, kin.tilt_rate * u_y, kin.yaw_rate)
        coupling = kin.tilt_rate * kin.yaw_rate
        alpha_h = (kin.tilt_accel * u_x - coupling * u_y, kin.tilt_accel * u_y + coupling * u_x, kin.yaw_accel)
        return force_h, omega_h, alpha_h
    (phi, phi1, phi2), (lat, lat1, lat2) = kin.trunk.path, kin.trunk.lateral
    (rho, rho1, rho2), (beta, beta1, beta2) = kin.trunk.roll, kin.trunk.pitch
    along = kin.speed_rate - 2.0 * lat1 * phi1 - lat * phi2
    across = kin.speed * phi1 + lat2 - lat * phi1**2
    c, s = np.cos(kin.yaw - phi), np.sin(kin.yaw - phi)
    force_h = (along * c + across * s, -along * s + across * c, kin.vertical_accel + STANDARD_GRAVITY_MPS2)
    cr, sr, cb, sb = np.cos(rho), np.sin(rho), np.cos(beta), np.sin(beta)
    omega_g = (rho1, beta1 * cr, beta1 * sr)
    alpha_g = (rho2, beta2 * cr - rho1 * beta1 * sr, beta2 * sr + rho1 * beta1 * cr)
    g_u = (cb * u_x, cr * u_y + sr * sb * u_x, sr * u_y - cr * sb * u_x)  # G u = Rx(rho) Ry(beta) u
    w_u = tuple(kin.tilt_rate * g for g in g_u)
    cross = (
        omega_g[1] * w_u[2] - omega_g[2] * w_u[1],
        omega_g[2] * w_u[0] - omega_g[0] * w_u[2],
        omega_g[0] * w_u[1] - omega_g[1] * w_u[0],
    )
    w_q = tuple(omega_g[j] + w_u[j] for j in range(3))
    a_q = tuple(alpha_g[j] + kin.tilt_accel * g_u[j] + cross[j] for j in range(3))
    omega_h = (w_q[0], w_q[1], w_q[2] + kin.yaw_rate)
    alpha_h = (a_q[0] - kin.yaw_rate * w_q[1], a_q[1] + kin.yaw_rate * w_q[0], a_q[2] + kin.yaw_accel)
    return force_h, omega_h, alpha_h


def _undo_gait(vectors: tuple[Vectors, ...], trunk: Trunk | None) -> tuple[Vectors, ...]:
    """Apply ``G^T = Ry(beta)^T Rx(rho)^T`` (a trunk's gait pitch and roll) to heading-frame vectors."""
    if trunk is None:
        return vectors
    cr, sr = np.cos(trunk.roll[0]), np.sin(trunk.roll[0])
    cb, sb = np.cos(trunk.pitch[0]), np.sin(trunk.pitch[0])
    out = []
    for v_x, v_y, v_z in vectors:
        w_y, w_z = cr * v_y + sr * v_z, -sr * v_y + cr * v_z
        out.append((cb * v_x - sb * w_z, w_y, sb * v_x + cb * w_z))
    return tuple(out)


def _board_vectors(kin: Kinematics, mount: np.ndarray) -> list[np.ndarray]:
    """Specific force, angular velocity ``W = R^T w`` and acceleration ``A = R^T alpha`` in board axes."""
    return _to_board(_undo_gait(_heading_vectors(kin), kin.trunk), kin, mount)


def angular_rate(kin: Kinematics, mount: np.ndarray) -> np.ndarray:
    """What a gyroscope on the board reads, ``W = R^T w`` in rad/s, board axes, shape (n, 3)."""
    return _board_vectors(kin, mount)[1]


def specific_force(kin: Kinematics, mount: np.ndarray, separation_m: float, n_sensors: int = 2) -> np.ndarray:
    """Specific force in m/s² at each sensor, board axes, shape (n, n_sensors, 3).

    Sensor 1 sits at ``(+d/2, 0, 0)`` and sensor 2 at ``(-d/2, 0, 0)``
    (``d = separation_m``); both are given in board axes (no misalignment).
    """
    force, w, a = _board_vectors(kin, mount)
    half = separation_m / 2.0
    lever = np.empty_like(force)
    lever[:, 0] = -(w[:, 1] ** 2 + w[:, 2] ** 2) * half
    lever[:, 1] = (a[:, 2] + w[:, 0] * w[:, 1]) * half
    lever[:, 2] = (w[:, 0] * w[:, 2] - a[:, 1]) * half
    out = np.empty((len(force), n_sensors, 3))
    out[:, 0] = force + lever
    if n_sensors == 2:
        out[:, 1] = force - lever
    return out


def integrate_path(
    kin: Kinematics, dt_s: float, carry: tuple[float, ...] | None = None
) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Horizontal position (m) by 4th-order (Hermite) integration of velocity.

    With a trunk (:class:`Trunk`) the path's velocity is integrated and the
    lateral sway added to it.

    Parameters
    ----------
    kin : Kinematics
        Motion at equidistant times.
    dt_s : float
        Sampling interval in s.
    carry : tuple or None
        ``(x, y, vx, vy, ax, ay)`` of the sample before the first one, as
        returned by the previous chunk; ``None`` starts at the origin.

    Returns
    -------
    tuple
        ``x_m``, ``y_m`` and the carry for the next chunk.
    """
    direction, turn_rate = (kin.yaw, kin.yaw_rate) if kin.trunk is None else kin.trunk.path[:2]
    cos, sin = np.cos(direction), np.sin(direction)
    vx, vy = kin.speed * cos, kin.speed * sin
    ax = kin.speed_rate * cos - kin.speed * turn_rate * sin
    ay = kin.speed_rate * sin + kin.speed * turn_rate * cos
    if carry is None:
        carry = (0.0, 0.0, vx[0], vy[0], ax[0], ay[0])
    x0, y0, pvx, pvy, pax, pay = carry
    out = []
    for p0, v, a, pv, pa in ((x0, vx, ax, pvx, pax), (y0, vy, ay, pvy, pay)):
        v_prev = np.concatenate([[pv], v[:-1]])
        a_prev = np.concatenate([[pa], a[:-1]])
        inc = dt_s / 2.0 * (v_prev + v) + dt_s**2 / 12.0 * (a_prev - a)
        out.append(p0 + np.cumsum(inc))
    carry = (out[0][-1], out[1][-1], vx[-1], vy[-1], ax[-1], ay[-1])
    if kin.trunk is None:
        return out[0], out[1], carry
    lateral = kin.trunk.lateral[0]  # the sideways sway, exact, on top of the path
    return out[0] - lateral * sin, out[1] + lateral * cos, carry
