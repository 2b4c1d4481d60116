"""A movement plan: what the person does when, as smooth channel primitives.

:class:`Plan` is a builder with a time cursor.  Each operation (rest, turn on
the spot, walk, lap, sit down, lie down, fall, stand up) appends primitives
to four channels and records the ground-truth annotations (activities, fall
impacts, pattern labels of travel segments).  Channels (world frame, z up):

* ``speed``: forward walking speed of the board centre in m/s (before gait
  modulation),
* ``yaw``: body yaw ψ in rad (x axis = initial facing direction),
* ``height``: vertical displacement of the board centre in m,
* ``tilt``: posture angle θ in rad about a horizontal body axis whose
  direction in the heading frame is ``axis_at(t)`` (changed only upright).

Operations may start ``lead_s`` before the cursor so that consecutive moves
overlap and a travel episode stays one uninterrupted bout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from carewatch.sim.profiles import Channel, Primitive

TRACK_HZ = 50.0


@dataclass(frozen=True)
class Checkpoint:
    """Builder state to roll back an episode that does not fit."""

    counts: tuple[int, ...]
    state: tuple[float, ...]


class Plan:
    """Builder of a movement plan (see module docstring)."""

    def __init__(self) -> None:
        self.speed = Channel()
        self.yaw = Channel()
        self.height = Channel()
        self.tilt = Channel()
        self.axis_changes: list[tuple[float, float]] = []
        self.labels: list[tuple[float, float, str]] = []
        self.activities: list[dict] = []
        self.falls: list[float] = []
        self.cursor_s = 0.0
        self.heading_rad = 0.0
        self.speed_mps = 0.0
        self.height_m = 0.0
        self.tilt_rad = 0.0
        self.x_m = 0.0
        self.y_m = 0.0

    # -- bookkeeping -------------------------------------------------------
    def _lists(self) -> tuple[list, ...]:
        return (
            self.speed.primitives,
            self.yaw.primitives,
            self.height.primitives,
            self.tilt.primitives,
            self.axis_changes,
            self.labels,
            self.activities,
            self.falls,
        )

    def checkpoint(self) -> Checkpoint:
        """Snapshot to :meth:`restore` later."""
        return Checkpoint(
            counts=tuple(len(items) for items in self._lists()),
            state=(self.cursor_s, self.heading_rad, self.speed_mps, self.height_m, self.tilt_rad, self.x_m, self.y_m),
        )

    def restore(self, checkpoint: Checkpoint) -> None:
        """Undo every operation since ``checkpoint`` was taken."""
        channels = (self.speed, self.yaw, self.height, self.tilt)
        for channel, count in zip(channels, checkpoint.counts[:4]):
            channel.truncate(count)
        for items, count in zip(self._lists()[4:], checkpoint.counts[4:]):
            del items[count:]
        (self.cursor_s, self.heading_rad, self.speed_mps, self.height_m, self.tilt_rad, self.x_m, self.y_m) = (
            checkpoint.state
        )

    def axis_at(self, t_s: np.ndarray) -> np.ndarray:
        """Direction (rad, heading frame) of the posture rotation axis at ``t_s``."""
        if not self.axis_changes:
            return np.zeros(len(t_s))
        times = np.array([c[0] for c in self.axis_changes])
        angles = np.concatenate([[0.0], [c[1] for c in self.axis_changes]])
        return angles[np.searchsorted(times, t_s, side="right")]

    def _set_axis(self, axis_rad: float, at_s: float) -> None:
        if abs(self.tilt_rad) > 1e-12:
            raise RuntimeError("posture axis may change only while upright")
        self.axis_changes.append((at_s, axis_rad))

    def _track(self, start_s: float, end_s: float, speed: list, yaw: list) -> None:
        """Advance the planned position by integrating an op's own primitives."""
        n = max(2, int(np.ceil((end_s - start_s) * TRACK_HZ)))
        t_s = start_s + (np.arange(n) + 0.5) * (end_s - start_s) / n
        v_ch, psi_ch = Channel(), Channel()
        for primitive in speed:
            v_ch.add(primitive)
        for primitive in yaw:
            psi_ch.add(primitive)
        v = v_ch.evaluate(t_s)[0] + self.speed_mps
        psi = psi_ch.evaluate(t_s)[0] + self.heading_rad
        dt_s = (end_s - start_s) / n
        self.x_m += float(np.sum(v * np.cos(psi)) * dt_s)
        self.y_m += float(np.sum(v * np.sin(psi)) * dt_s)

    # -- operations ---------------------------------------------------------
    def rest(self, duration_s: float) -> None:
        """Stay still for ``duration_s``."""
        self.cursor_s += duration_s

    def turn(self, angle_rad: float, duration_s: float, label: str, lead_s: float = 0.0) -> None:
        """Turn on the spot by ``angle_rad`` (counter-clockwise positive)."""
        start = self.cursor_s - lead_s
        self.yaw.add(Primitive(start, duration_s, angle_rad))
        self.heading_rad += angle_rad
        self.cursor_s = start + duration_s
        self.activities.append({"type": "turn", "start": start, "end": self.cursor_s})
        self.labels.append((start, self.cursor_s, label))

    def walk(
        self,
        distance_m: float,
        speed_mps: float,
        ramp_s: float,
        label: str,
        *,
        lead_s: float = 0.0,
        bends: tuple[tuple[float, float, float], ...] = (),
        stop: bool = True,
    ) -> None:
        """Walk ``distance_m`` (approximately, before gait modulation).

        Parameters
        ----------
        distance_m : float
            Path length in m.
        speed_mps : float
            Cruise speed in m/s.
        ramp_s : float
            Duration of the speed-up and slow-down ramps in s.
        label : str
            Pattern label of this travel.
        lead_s : float
            Start this many s before the cursor (overlap with the previous op).
        bends : tuple of (fraction, angle_rad, duration_s)
            Heading changes while walking, placed at ``fraction`` of the cruise.
        stop : bool
            Slow down to standstill at the end; otherwise keep walking (a fall
            or another op takes over at the cursor).
        """
        start = self.cursor_s - lead_s
        ramp_s = min(ramp_s, distance_m / speed_mps)
        cruise_s = distance_m / speed_mps - ramp_s * (1.0 if stop else 0.5)
        speed = [Primitive(start, ramp_s, speed_mps)]
        cruise_start = start + ramp_s
        yaw = [Primitive(cruise_start + frac * max(cruise_s - dur, 0.0), dur, angle) for frac, angle, dur in bends]
        end = cruise_start + cruise_s
        if stop:
            speed.append(Primitive(end, ramp_s, -speed_mps))
            end += ramp_s
        self._commit(start, end, speed, yaw, label)

    def lap(
        self,
        radius_m: float,
        laps: float,
        speed_mps: float,
        ramp_s: float,
        label: str,
        *,
        lead_s: float = 0.0,
        step_s: float = 2.0,
        axis_ratio: float = 1.0,
        phase_rad: float = 0.0,
    ) -> None:
        """Walk ``laps`` circles of ``radius_m`` (sign of ``laps`` = direction).

        The turn rate ``speed / radius`` is a chain of yaw steps of duration
        ``step_s`` spaced ``step_s / 2`` apart, whose rates sum to a constant
        with smooth ramp-in and ramp-out.  With ``axis_ratio`` > 1 the laps
        are ellipses of semi-axes ``radius * sqrt(ratio)`` and
        ``radius / sqrt(ratio)``: each step turns in proportion to the
        curvature ``1 / rho`` at its heading ``phi`` (relative to the major
        axis, starting at ``phase_rad``), ``rho(phi) = a² b² / (a² sin² phi
        + b² cos² phi)^1.5``.
        """
        start = self.cursor_s - lead_s
        total_rad = 2.0 * np.pi * laps
        rate = speed_mps / radius_m
        count = max(2, int(np.ceil(abs(total_rad) / (rate * step_s / 2.0))))
        turn_start = start + ramp_s + 1.0
        deltas = np.full(count, total_rad / count)
        if axis_ratio != 1.0:
            major, minor = np.sqrt(axis_ratio), 1.0 / np.sqrt(axis_ratio)
            for _ in range(4):  # headings from the steps, steps from the headings' curvature
                phi = phase_rad + np.cumsum(deltas) - deltas / 2.0
                curvature = (major**2 * np.sin(phi) ** 2 + minor**2 * np.cos(phi) ** 2) ** 1.5
                deltas = total_rad * curvature / curvature.sum()
        yaw = [Primitive(turn_start + k * step_s / 2.0, step_s, float(d)) for k, d in enumerate(deltas)]
        down = turn_start + (count + 1) * step_s / 2.0 + 1.0
        speed = [Primitive(start, ramp_s, speed_mps), Primitive(down, ramp_s, -speed_mps)]
        self._commit(start, down + ramp_s, speed, yaw, label)

    def _commit(self, start: float, end: float, speed: list, yaw: list, label: str) -> None:
        for primitive in speed:
            self.speed.add(primitive)
        for primitive in yaw:
            self.yaw.add(primitive)
        self._track(start, end, speed, yaw)
        self.speed_mps += sum(p.delta for p in speed)
        self.heading_rad += sum(p.delta for p in yaw)
        self.cursor_s = end
        self.labels.append((start, end, label))

    def _posture(self, kind: str, tilt_rad: float, drop: Primitive, axis_rad: float | None = None) -> None:
        start = self.cursor_s
        if axis_rad is not None:
            self._set_axis(axis_rad, start)
        self.height.add(drop)
        self.tilt.add(Primitive(start, drop.end_s - start, tilt_rad))
        self.height_m += drop.delta
        self.tilt_rad += tilt_rad
        self.cursor_s = drop.end_s
        self.activities.append({"type": kind, "start": start, "end": self.cursor_s})

    def fall(self, angle_rad: float, axis_rad: float, drop_m: float, t1_s: float, t2_s: float) -> None:
        """Fall: rotate ``angle_rad`` and drop ``drop_m`` ending in an impact.

        The body drops with a first acceleration bump of ``t1_s`` and is
        stopped by an impact bump of ``t2_s``; the walking speed fades out
        over the whole fall.  The impact time (peak) is recorded.
        """
        start = self.cursor_s
        if self.speed_mps:
            speed = [Primitive(start, t1_s + t2_s, -self.speed_mps)]
            self.speed.add(speed[0])
            self._track(start, start + t1_s + t2_s, speed, [])
            self.speed_mps = 0.0
        drop = Primitive(start, t1_s, -drop_m, t2_s=t2_s, kind="impact")
        self._posture("fall", angle_rad, drop, axis_rad)
        self.falls.append(start + t1_s + t2_s / 2.0)

    def sit_down(self, tilt_rad: float, drop_m: float, t1_s: float, t2_s: float) -> None:
        """Sit down into a chair, leaning back by ``tilt_rad``, landing softly."""
        drop = Primitive(self.cursor_s, t1_s, -drop_m, t2_s=t2_s, kind="impact")
        self._posture("sit", -tilt_rad, drop, np.pi / 2.0)

    def lie_down(self, angle_rad: float, axis_rad: float, drop_m: float, duration_s: float) -> None:
        """Lie down slowly (no impact) onto a bed."""
        drop = Primitive(self.cursor_s, duration_s, -drop_m)
        self._posture("lie", angle_rad, drop, axis_rad)

    def stand_up(self, duration_s: float) -> None:
        """Return to upright standing height and posture."""
        drop = Primitive(self.cursor_s, duration_s, -self.height_m)
        self._posture("stand_up", -self.tilt_rad, drop)
        self.height_m = 0.0
        self.tilt_rad = 0.0
