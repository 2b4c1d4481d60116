"""A foot model for the simulator: the slipper board rides on a foot, not on the walker's centre.

The walker's planned path (the body model of :mod:`carewatch.sim.motion`)
places footprints; one foot steps from footprint to footprint, stride by
stride, with the phases of real gait (fractions of the stride time ``T``):

* **foot flat** (stance, at rest on the floor);
* **heel off**: the foot rolls over the toe, pitching nose-down to ``θ_off``;
* **swing**: the foot travels to the next footprint on a minimum-jerk path,
  lifted by ``clearance_m``, pitching from ``θ_off`` to the toe-up ``−θ_strike``,
  rolling by up to ``roll_rad`` and turning to the next footprint's heading;
* **heel rocker**: the heel strikes and the foot rolls flat over it.

The heel strike rings through the sole as a damped ~40 Hz vibration of
5–12 g (made zero-mean: it does not change the foot's velocity), which clips
a ±3 g board.  Footprints carry the walker's heading plus a toe-out angle.
When the walker stops, the stride in progress completes and the foot rests
flat; a turn on the spot is a series of pivoting strides.

The board lies on the foot with its x axis along the foot's long axis and
its sensors at ``±d/2``; its specific force is ``Rᵀ (p̈ᵢ + g)`` at each sensor
position ``pᵢ``, computed from the rigid foot's pose on a 4× finer grid and
averaged down to the sampling rate.  The gyroscope (IMU boards) reads the
body-frame angular rate.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, fields

import numpy as np

from carewatch.signal.types import STANDARD_GRAVITY_MPS2
from carewatch.signal.windows import runs

OVERSAMPLE = 4


@dataclass(frozen=True)
class FootGait:
    """One person's stepping, drawn per simulation (elderly: slow, short strides, long stance)."""

    stride_hz: float
    flat_fraction: float
    heel_off_fraction: float
    swing_fraction: float
    heel_off_rad: float
    strike_rad: float
    clearance_m: float
    roll_rad: float
    toe_out_rad: float
    step_width_m: float
    impact_g: float
    foot_length_m: float = 0.25
    board_from_heel_m: float = 0.11
    board_height_m: float = 0.03

    @classmethod
    def draw(cls, rng: np.random.Generator, *, shuffling: bool = False) -> FootGait:
        """An elderly walker; ``shuffling``: very short, flat, low strides."""
        if shuffling:
            return cls(
                stride_hz=float(rng.uniform(0.6, 0.8)),
                flat_fraction=float(rng.uniform(0.45, 0.55)),
                heel_off_fraction=0.12,
                swing_fraction=0.3,
                heel_off_rad=float(rng.uniform(0.15, 0.3)),
                strike_rad=float(rng.uniform(0.05, 0.15)),
                clearance_m=float(rng.uniform(0.01, 0.02)),
                roll_rad=float(rng.uniform(0.0, 0.04)),
                toe_out_rad=float(rng.uniform(0.05, 0.25)),
                step_width_m=float(rng.uniform(0.1, 0.16)),
                impact_g=float(rng.uniform(1.5, 3.0)),
            )
        return cls(
            stride_hz=float(rng.uniform(0.8, 1.0)),
            flat_fraction=float(rng.uniform(0.3, 0.4)),
            heel_off_fraction=float(rng.uniform(0.15, 0.2)),
            swing_fraction=float(rng.uniform(0.35, 0.4)),
            heel_off_rad=float(rng.uniform(0.6, 1.1)),
            strike_rad=float(rng.uniform(0.2, 0.4)),
            clearance_m=float(rng.uniform(0.04, 0.08)),
            roll_rad=float(rng.uniform(0.1, 0.3)),
            toe_out_rad=float(rng.uniform(0.05, 0.25)),
            step_width_m=float(rng.uniform(0.08, 0.14)),
            impact_g=float(rng.uniform(5.0, 12.0)),
        )


@dataclass(frozen=True)
class FootMotion:
    """The foot's pose on the fine grid and what the board reads at the sampling rate."""

    t: np.ndarray
    specific_force_mps2: np.ndarray
    """(n, 2, 3): sensor 1 at +d/2, sensor 2 at −d/2 along the board's x axis, board axes."""
    rate_radps: np.ndarray
    """(n, 3): angular rate, board axes."""
    x: np.ndarray
    y: np.ndarray
    speed_mps: np.ndarray
    flat: np.ndarray
    """Foot flat on the floor (the zero-velocity truth)."""


def _rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (foot → world), shape (n, 3, 3)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    r = np.empty((len(yaw), 3, 3))
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = -sp, cp * sr, cp * cr
    return r


def _board_readings(
    centre: np.ndarray,
    yaw: np.ndarray,
    pitch: np.ndarray,
    roll: np.ndarray,
    separation_m: float,
    fine_hz: float,
    chunk: int = 1 << 16,
) -> tuple[np.ndarray, np.ndarray]:
    """Specific force at both sensors (n, 2, 3) and angular rate (n, 3), board axes, chunk by chunk.

    Accelerations and rates are central differences of the pose; each chunk
    carries two samples of overlap so the differences are those of the whole.
    """
    n = len(centre)
    half = np.array([separation_m / 2, 0.0, 0.0])
    gravity = np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])
    dt = 1.0 / fine_hz
    force = np.empty((n, 2, 3))
    rate = np.empty((n, 3))
    for lo in range(0, n, chunk):
        a, b = max(0, lo - 2), min(n, lo + chunk + 2)
        rotation = _rotation(yaw[a:b], pitch[a:b], roll[a:b])
        keep = slice(lo - a, lo - a + min(chunk, n - lo))
        for k, sign in enumerate((1.0, -1.0)):
            point = centre[a:b] + sign * np.einsum("nij,j->ni", rotation, half)
            accel = np.gradient(np.gradient(point, dt, axis=0), dt, axis=0)
            force[lo : lo + chunk, k] = np.einsum("nji,nj->ni", rotation, accel + gravity)[keep]
        # Angular rate in the foot frame: ω× = Rᵀ Ṙ.
        spin = np.einsum("nji,njk->nik", rotation, np.gradient(rotation, dt, axis=0))
        rate[lo : lo + chunk] = np.column_stack([spin[:, 2, 1], spin[:, 0, 2], spin[:, 1, 0]])[keep]
    return force, rate


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _strides(t: np.ndarray, moving: np.ndarray, gait: FootGait) -> list[tuple[int, int]]:
    """Stride start/stop indices on the fine grid: back to back while the walker moves."""
    period = int(round(len(t) / (t[-1] - t[0]) / gait.stride_hz)) if len(t) > 1 else 1
    strides, i = [], 0
    while i + period < len(t):
        if moving[i]:
            strides.append((i, i + period))
            i += period
        else:
            i += 1
    return strides


FOOT_CHUNK_S = 1800.0
"""The foot model works on a 4x finer grid; a long recording is made this long at a time (s), cut in rests."""
CUT_REST_S = 2.0
"""A chunk is cut in the middle of a rest at least this long, s (the foot flat and still on both sides)."""


def foot_motion_in_chunks(
    t: np.ndarray,
    walker_x: np.ndarray,
    walker_y: np.ndarray,
    walker_yaw: np.ndarray,
    walker_moving: np.ndarray,
    gait: FootGait,
    *,
    separation_m: float,
    sampling_hz: float,
    rng: np.random.Generator,
    chunk_s: float = FOOT_CHUNK_S,
) -> FootMotion:
    """:func:`foot_motion` of a recording of any length, in bounded memory.

    The recording is made ``chunk_s`` at a time, each chunk ending in the
    middle of the first rest of at least :data:`CUT_REST_S` after its
    nominal end (a walk is never cut; without a rest the chunk grows), and
    the pieces are joined: at a rest the foot is flat and still on both
    sides, so its readings join as they would have been made at once.
    """
    n = len(t)
    target = max(1, int(chunk_s * sampling_hz))
    rests = runs(~np.asarray(walker_moving, dtype=bool))
    rests = rests[rests[:, 1] - rests[:, 0] >= int(CUT_REST_S * sampling_hz)]
    cuts = [0]
    while n - cuts[-1] > target:
        after = rests[(rests[:, 0] + rests[:, 1]) // 2 > cuts[-1] + target]
        if not len(after):
            break
        cuts.append(int(after[0].sum() // 2))
    cuts.append(n)
    pieces = [
        foot_motion(
            t[lo:hi],
            walker_x[lo:hi],
            walker_y[lo:hi],
            walker_yaw[lo:hi],
            walker_moving[lo:hi],
            gait,
            separation_m=separation_m,
            sampling_hz=sampling_hz,
            rng=rng,
        )
        for lo, hi in itertools.pairwise(cuts)
    ]
    if len(pieces) == 1:
        return pieces[0]
    return FootMotion(
        **{f.name: np.concatenate([getattr(piece, f.name) for piece in pieces]) for f in fields(FootMotion)}
    )


def foot_motion(
    t: np.ndarray,
    walker_x: np.ndarray,
    walker_y: np.ndarray,
    walker_yaw: np.ndarray,
    walker_moving: np.ndarray,
    gait: FootGait,
    *,
    separation_m: float,
    sampling_hz: float,
    rng: np.random.Generator,
) -> FootMotion:
    """The board's readings for the foot of a walker on the given path.

    Parameters
    ----------
    t : ndarray
        Sample times at ``sampling_hz``, s.
    walker_x, walker_y, walker_yaw : ndarray
        The walker's planar path (m) and heading (rad) at ``t``.
    walker_moving : ndarray of bool
        The walker walks or turns.
    gait : FootGait
    separation_m : float
        Distance between the board's sensors, m.
    sampling_hz : float
    rng : numpy.random.Generator
        Draws the strike vibrations.
    """
    fine_hz = sampling_hz * OVERSAMPLE
    n_fine = len(t) * OVERSAMPLE
    tf = t[0] + (np.arange(n_fine) - (OVERSAMPLE - 1) / 2) / fine_hz
    wx, wy = np.interp(tf, t, walker_x), np.interp(tf, t, walker_y)
    wyaw = np.interp(tf, t, np.unwrap(walker_yaw))
    moving = np.interp(tf, t, walker_moving.astype(float)) > 0.5

    # Footprints: the walker's position, a half step width to the side, toed out.
    side = gait.step_width_m / 2

    def footprint(i: int) -> tuple[float, float, float]:
        return (wx[i] - side * np.sin(wyaw[i]), wy[i] + side * np.cos(wyaw[i]), wyaw[i] + gait.toe_out_rad)

    heel_back = gait.board_from_heel_m
    toe_fwd = gait.foot_length_m - gait.board_from_heel_m
    h = gait.board_height_m
    px, py, pz = np.empty(n_fine), np.empty(n_fine), np.full(n_fine, h)
    yaw, pitch, roll = np.empty(n_fine), np.zeros(n_fine), np.zeros(n_fine)
    flat = np.ones(n_fine, dtype=bool)
    impacts: list[int] = []
    fx, fy, fyaw = footprint(0)
    done = 0
    for start, stop in _strides(tf, moving, gait):
        px[done:start], py[done:start], yaw[done:start] = fx, fy, fyaw
        nx, ny, nyaw = footprint(min(stop, n_fine - 1))
        length = stop - start
        a = start + int(gait.flat_fraction * length)
        b = a + int(gait.heel_off_fraction * length)
        c = b + int(gait.swing_fraction * length)
        px[start:a], py[start:a], yaw[start:a] = fx, fy, fyaw
        # Heel off: rotation about the toe, nose down.
        tau = (np.arange(a, b) - a + 1) / (b - a)
        th = gait.heel_off_rad * (1 - np.cos(np.pi * tau)) / 2
        pitch[a:b] = th
        along = toe_fwd - toe_fwd * np.cos(th) + h * np.sin(th)
        up = toe_fwd * np.sin(th) + h * np.cos(th)
        px[a:b], py[a:b] = fx + along * np.cos(fyaw), fy + along * np.sin(fyaw)
        pz[a:b], yaw[a:b] = up, fyaw
        flat[a:stop] = False
        # Heel rocker at the next footprint: rotation about the heel, toe up, ending flat.
        tau = (np.arange(c, stop) - c + 1) / (stop - c)
        th_r = -gait.strike_rad * (1 + np.cos(np.pi * tau)) / 2
        back = heel_back * np.cos(th_r) + h * np.sin(th_r) - heel_back
        rise = -heel_back * np.sin(th_r) + h * np.cos(th_r)
        pitch[c:stop] = th_r
        px[c:stop], py[c:stop] = nx + back * np.cos(nyaw), ny + back * np.sin(nyaw)
        pz[c:stop], yaw[c:stop] = rise, nyaw
        # Swing: minimum-jerk from the end of heel-off to the start of the rocker.
        s = _min_jerk((np.arange(b, c) - b + 1) / (c - b + 1))
        x0, y0, z0 = px[b - 1], py[b - 1], pz[b - 1]
        x1 = nx + (heel_back * np.cos(-gait.strike_rad) + h * np.sin(-gait.strike_rad) - heel_back) * np.cos(nyaw)
        y1 = ny + (heel_back * np.cos(-gait.strike_rad) + h * np.sin(-gait.strike_rad) - heel_back) * np.sin(nyaw)
        z1 = -heel_back * np.sin(-gait.strike_rad) + h * np.cos(-gait.strike_rad)
        px[b:c], py[b:c] = x0 + (x1 - x0) * s, y0 + (y1 - y0) * s
        pz[b:c] = z0 + (z1 - z0) * s + gait.clearance_m * np.sin(np.pi * s) ** 2
        pitch[b:c] = gait.heel_off_rad + (-gait.strike_rad - gait.heel_off_rad) * s
        roll[b:c] = gait.roll_rad * np.sin(np.pi * s) * np.sin(2 * np.pi * s + 0.5)
        yaw[b:c] = fyaw + (nyaw - fyaw) * s
        impacts.append(c)
        fx, fy, fyaw = nx, ny, nyaw
        done = stop
    px[done:], py[done:], yaw[done:] = fx, fy, fyaw

    centre = np.column_stack([px, py, pz])
    force, rate = _board_readings(centre, yaw, pitch, roll, separation_m, fine_hz)
    ring = np.zeros(n_fine)
    decay = np.arange(int(0.06 * fine_hz)) / fine_hz
    envelope = np.exp(-decay / 0.012)
    wave = envelope * np.sin(2 * np.pi * 40.0 * decay)
    wave -= envelope * (wave.sum() / envelope.sum())  # zero mean: the ringing leaves the velocity as it was
    for i in impacts:
        pulse = gait.impact_g * STANDARD_GRAVITY_MPS2 * rng.uniform(0.8, 1.2) * wave
        stop = min(n_fine, i + len(pulse))
        ring[i:stop] += pulse[: stop - i]
    force[:, :, 2] += ring[:, None]
    force[:, :, 0] -= 0.5 * ring[:, None]

    def down(values: np.ndarray) -> np.ndarray:
        return values.reshape(len(t), OVERSAMPLE, *values.shape[1:]).mean(axis=1)

    velocity = np.gradient(centre[:, :2], 1 / fine_hz, axis=0)
    return FootMotion(
        t=t,
        specific_force_mps2=down(force),
        rate_radps=down(rate),
        x=down(px),
        y=down(py),
        speed_mps=down(np.hypot(velocity[:, 0], velocity[:, 1])),
        flat=down(flat.astype(float)) > 0.99,
    )
