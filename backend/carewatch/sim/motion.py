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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.sim.plan import Plan


@dataclass(frozen=True)
class Gait:
    """Walking style on top of the planned speed and heading.

    Amplitudes scale with the planned speed relative to
    ``reference_speed_mps`` so they vanish when the person stops.
    """

    step_hz: float = 1.8
    speed_modulation: float = 0.0
    bounce_m: float = 0.0
    sway_rad: float = 0.0
    phase_rad: float = 0.0
    reference_speed_mps: float = 0.8

    @classmethod
    def draw(cls, kind: str, rng: np.random.Generator) -> Gait:
        """``smooth``: constant cruise; ``steps``: ±20–30 % speed at 1.6–2 Hz."""
        if kind == "smooth":
            return cls()
        return cls(
            step_hz=float(rng.uniform(1.6, 2.0)),
            speed_modulation=float(rng.uniform(0.2, 0.3)),
            bounce_m=float(rng.uniform(0.015, 0.025)),
            sway_rad=float(rng.uniform(0.03, 0.06)),
            phase_rad=float(rng.uniform(0.0, 2.0 * np.pi)),
        )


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


def _modulated(
    base: tuple[np.ndarray, ...], amplitude: float, wave_rad: np.ndarray, omega: float
) -> tuple[np.ndarray, ...]:
    """``amplitude * base * sin(wave)`` and its two derivatives."""
    b, b1, b2 = base
    s, c = np.sin(wave_rad), np.cos(wave_rad)
    return (
        amplitude * b * s,
        amplitude * (b1 * s + b * omega * c),
        amplitude * (b2 * s + 2.0 * b1 * omega * c - b * omega**2 * s),
    )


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
    if gait.sway_rad:
        sway = _modulated(base, gait.sway_rad / ref, wave / 2.0, omega / 2.0)
        yaw, yaw_rate, yaw_accel = yaw + sway[0], yaw_rate + sway[1], yaw_accel + sway[2]
    if gait.bounce_m:
        height_accel = height_accel + _modulated(base, gait.bounce_m / ref, wave, omega)[2]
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


def specific_force(kin: Kinematics, mount: np.ndarray, separation_m: float, n_sensors: int = 2) -> np.ndarray:
    """Specific force in m/s² at each sensor, board axes, shape (n, n_sensors, 3).

    Sensor 1 sits at ``(+d/2, 0, 0)`` and sensor 2 at ``(-d/2, 0, 0)``
    (``d = separation_m``); both are given in board axes (no misalignment).
    """
    u_x, u_y = np.cos(kin.axis), np.sin(kin.axis)
    force_h = (kin.speed_rate, kin.speed * kin.yaw_rate, kin.vertical_accel + STANDARD_GRAVITY_MPS2)
    omega_h = (kin.tilt_rate * u_x, kin.tilt_rate * u_y, kin.yaw_rate)
    coupling = kin.tilt_rate * kin.yaw_rate
    alpha_h = (kin.tilt_accel * u_x - coupling * u_y, kin.tilt_accel * u_y + coupling * u_x, kin.yaw_accel)
    force, w, a = _to_board((force_h, omega_h, alpha_h), kin, mount)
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
    cos, sin = np.cos(kin.yaw), np.sin(kin.yaw)
    vx, vy = kin.speed * cos, kin.speed * sin
    ax = kin.speed_rate * cos - kin.speed * kin.yaw_rate * sin
    ay = kin.speed_rate * sin + kin.speed * kin.yaw_rate * cos
    if carry is None:
        carry = (0.0, 0.0, vx[0], vy[0], ax[0], ay[0])
    x0, y0, pvx, pvy, pax, pay = carry
    out = []
    for p0, v, a, pv, pa in ((x0, vx, ax, pvx, pax), (y0, vy, ay, pvy, pay)):
        v_prev = np.concatenate([[pv], v[:-1]])
        a_prev = np.concatenate([[pa], a[:-1]])
        inc = dt_s / 2.0 * (v_prev + v) + dt_s**2 / 12.0 * (a_prev - a)
        out.append(p0 + np.cumsum(inc))
    return out[0], out[1], (out[0][-1], out[1][-1], vx[-1], vy[-1], ax[-1], ay[-1])
