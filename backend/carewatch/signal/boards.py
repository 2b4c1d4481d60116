"""Board kinds as data: what each board measures, how its counts become SI units, where heading comes from.

One :class:`BoardSpec` per kind, in :data:`BOARDS`:

* ``pair`` — the paper's board: two 3-axis analog accelerometers (±3 g) on the
  ATmega128's 10-bit ADC at 162 Hz, 0.10 m apart along the board's x axis;
* ``single`` — the same board with one accelerometer;
* ``imu`` — the **IMU slipper board** (its gyroscope gives heading on the foot
  mount; the clothing pipeline does not read a gyroscope yet): an ST LSM6DSO 6-axis IMU (accelerometer
  ±16 g, gyroscope ±2000 °/s, 16-bit two's complement) at its standard output
  rate of 104 Hz.  The LSM6DSO is chosen because it is the most widely used
  6-axis part in wearables (low-power high-performance mode 0.55 mA at 104 Hz,
  a 9 kB FIFO so the microcontroller reads in bursts, I²C up to 1 MHz) and its
  datasheet sensitivities are fixed per range (0.488 mg/LSB at ±16 g,
  70 mdps/LSB at ±2000 °/s).  104 Hz keeps ten samples in every 0.1 s stance
  of a brisk stride; the gait content of a foot lies below 20 Hz.

The radio frame's byte 7 is the board's ``radio_code`` (``docs/protocol.md``):
the paper's boards keep sending 1 or 2 (their sensor count, as before); 3 is
the IMU frame.  Heading is a property of the board *and* where it is worn
(:meth:`BoardSpec.heading_source`): a gyroscope sees turns anywhere; the pair
sees the turns of a trunk (the paper's rotation estimate; slow curves hide in
the trunk's unseen lean and roll, :data:`SHAPE_LIMITS`) but not on a foot,
whose roll about the pair's own axis is invisible to it (≥ 39° of heading
error per stride, ``docs/pipeline.md``); one accelerometer sees none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from carewatch.signal.types import (
    ADC_FULL_SCALE_COUNTS,
    DEFAULT_MOUNT,
    NOMINAL_RANGE_G,
    NOMINAL_SAMPLING_HZ,
    STANDARD_GRAVITY_MPS2,
    Calibration,
    Recording,
)


class BoardKind(StrEnum):
    """The kinds of board CareWatch knows."""

    PAIR = "pair"
    SINGLE = "single"
    IMU = "imu"


class HeadingSource(StrEnum):
    """Where a result's heading (and so its path and travel pattern) comes from."""

    GYRO = "gyro"
    """The board's gyroscope (IMU board), on any mount."""
    PAIR = "pair"
    """The accelerometer pair's rotation estimate on a rigid trunk (body mount)."""
    NONE = "none"
    """No heading: the pair or one accelerometer on a foot, one accelerometer anywhere."""


NO_HEADING_REASONS = {
    (BoardKind.PAIR, "foot"): (
        "an accelerometer pair along a foot cannot see the foot's roll, so its heading is wrong by tens of "
        "degrees every stride: shapes and travel patterns need the IMU slipper board (gyroscope)"
    ),
    (BoardKind.SINGLE, "foot"): (
        "one accelerometer cannot see turns: shapes and travel patterns need the IMU slipper board (gyroscope)"
    ),
    (BoardKind.SINGLE, "body"): (
        "one accelerometer cannot see turns: shapes and travel patterns need the pair of accelerometers or a gyroscope"
    ),
}

SHAPE_LIMITS = {
    (BoardKind.PAIR, "body"): (
        "on a real trunk the pair sees turns but not slow curves (the trunk's lean and roll, which it cannot "
        "see, bend a straight walk as much as a walk round a table bends), so a walk is drawn as straight legs "
        "between turns and circling (lapping) is not found: for that, the IMU board"
    ),
}
"""What a board that sees heading still cannot see of a walk's shape, in plain words."""


@dataclass(frozen=True)
class BoardSpec:
    """What one kind of board measures.

    Attributes
    ----------
    kind : BoardKind
    radio_code : int
        Byte 7 of the board's radio frame.
    part : str
        The sensor part(s), for people.
    accelerometers : int
        3-axis accelerometers on the board (1 or 2).
    has_gyro : bool
        A 3-axis gyroscope (channels after the accelerometers').
    accel_range_g : float
        Full scale of each accelerometer axis, ±g.
    gyro_range_dps : float or None
        Full scale of each gyroscope axis, ±°/s.
    accel_counts_per_g : float
        Nominal accelerometer sensitivity, counts per g (datasheet).
    gyro_counts_per_dps : float or None
        Nominal gyroscope sensitivity, counts per °/s (datasheet).
    bits : int
        Resolution of each channel.
    signed : bool
        Two's complement counts around 0 (digital part), else offset binary 0..2^bits−1 (ADC).
    sampling_hz : float
        Sample rate, Hz.
    separation_m : float or None
        Distance between the two accelerometers along the board's x axis, m (pair only).
    """

    kind: BoardKind
    radio_code: int
    part: str
    accelerometers: int
    has_gyro: bool
    accel_range_g: float
    gyro_range_dps: float | None
    accel_counts_per_g: float
    gyro_counts_per_dps: float | None
    bits: int
    signed: bool
    sampling_hz: float
    separation_m: float | None = None

    @property
    def n_channels(self) -> int:
        """Counts per sample: 3 per accelerometer, 3 for a gyroscope."""
        return 3 * self.accelerometers + (3 if self.has_gyro else 0)

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Channel names in frame order (the ``analyze`` CSV header without ``t``)."""
        if self.has_gyro:
            return ("ax", "ay", "az", "gx", "gy", "gz")
        if self.accelerometers == 1:
            return ("ax", "ay", "az")
        return tuple(f"a{s + 1}{axis}" for s in range(self.accelerometers) for axis in "xyz")

    @property
    def counts_min(self) -> int:
        return -(1 << (self.bits - 1)) if self.signed else 0

    @property
    def counts_max(self) -> int:
        return (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1

    @property
    def accel_counts_per_mps2(self) -> float:
        """Nominal accelerometer sensitivity, counts per m/s²."""
        return self.accel_counts_per_g / STANDARD_GRAVITY_MPS2

    @property
    def gyro_counts_per_radps(self) -> float | None:
        """Nominal gyroscope sensitivity, counts per rad/s."""
        if self.gyro_counts_per_dps is None:
            return None
        return self.gyro_counts_per_dps / math.radians(1.0)

    @property
    def accel_zero_counts(self) -> float:
        return 0.0 if self.signed else ADC_FULL_SCALE_COUNTS / 2

    def heading_source(self, mount: str) -> HeadingSource:
        """Where heading comes from on this board worn at ``mount`` (``foot`` or ``body``)."""
        if self.has_gyro:
            return HeadingSource.GYRO
        if self.accelerometers == 2 and mount == "body":
            return HeadingSource.PAIR
        return HeadingSource.NONE

    def no_heading_reason(self, mount: str) -> str | None:
        """In plain words, why this board worn at ``mount`` gives no shapes (None when it does)."""
        if self.heading_source(mount) is not HeadingSource.NONE:
            return None
        return NO_HEADING_REASONS[(self.kind, mount)]

    def measures(self, mount: str) -> str:
        """What this board worn at ``mount`` measures, in plain words for carers."""
        reason = self.no_heading_reason(mount)
        worn = "in a slipper" if mount == "foot" else "in clothing"
        if reason is None:
            limit = SHAPE_LIMITS.get((self.kind, mount))
            if limit is not None:
                return f"Worn {worn}: speed, distance, activity, falls, and the turns of walks (pacing, random travel); {limit}."
            return f"Worn {worn}: speed, distance, activity, falls, and the shape of walks (travel patterns)."
        return f"Worn {worn}: speed, distance, activity and falls. No walk shapes or travel patterns: {reason}."

    def nominal_calibration(self, *, mount: str = DEFAULT_MOUNT, sampling_hz: float | None = None) -> Calibration:
        """Datasheet offsets and sensitivities of this kind."""
        n = 3 * self.accelerometers
        gyro = self.gyro_counts_per_radps
        return Calibration(
            zero_counts=np.full(n, self.accel_zero_counts),
            counts_per_mps2=np.full(n, self.accel_counts_per_mps2),
            misalignment_rad=0.0,
            separation_m=self.separation_m,
            sampling_hz=self.sampling_hz if sampling_hz is None else sampling_hz,
            source="nominal",
            mount=mount,
            kind=self.kind.value,
            gyro_zero_counts=None if gyro is None else np.zeros(3),
            counts_per_radps=None if gyro is None else np.full(3, gyro),
        )

    def recording(
        self, t: np.ndarray, counts: np.ndarray, calibration: Calibration, *, source: str = "db"
    ) -> Recording:
        """A recording of stored counts ``(n, n_channels)`` sampled at ``t`` (s).

        The accelerometers stay in counts (the pipelines convert them with
        ``calibration`` and find clipped samples on the rails); a gyroscope's
        counts become rad/s with the calibration's offsets and sensitivities.
        """
        n_acc = 3 * self.accelerometers
        samples = np.asarray(counts[:, :n_acc]).reshape(len(counts), self.accelerometers, 3)
        gyro = None
        if self.has_gyro:
            zero = calibration.gyro_zero_counts if calibration.gyro_zero_counts is not None else np.zeros(3)
            gain = calibration.counts_per_radps
            if gain is None:
                gain = np.full(3, self.gyro_counts_per_radps)
            gyro = (np.asarray(counts[:, n_acc : n_acc + 3], dtype=np.float64) - zero) / gain
        return Recording(
            t=t,
            samples=samples,
            units="counts",
            sampling_hz=self.sampling_hz,
            source=source,
            separation_m=calibration.separation_m if self.accelerometers == 2 else None,
            meta={"board": self.kind.value},
            gyro_radps=gyro,
        )

    def counts_from_si(
        self, acc_mps2: np.ndarray, gyro_radps: np.ndarray | None, calibration: Calibration | None = None
    ) -> np.ndarray:
        """Counts ``(n, n_channels)`` int16 a board of this kind would send, rounded and clipped to its range.

        Parameters
        ----------
        acc_mps2 : ndarray, shape (n, accelerometers, 3)
            Specific force, m/s².
        gyro_radps : ndarray, shape (n, 3), or None
            Angular rate, rad/s (required for a board with a gyroscope).
        calibration : Calibration, optional
            The board's true offsets and sensitivities (default: nominal).
        """
        cal = calibration or self.nominal_calibration()
        n = len(acc_mps2)
        flat = np.asarray(acc_mps2, dtype=np.float64).reshape(n, -1)
        parts = [cal.zero_counts + cal.counts_per_mps2 * flat]
        if self.has_gyro:
            if gyro_radps is None:
                raise ValueError(f"a {self.kind} board needs the angular rate")
            zero = cal.gyro_zero_counts if cal.gyro_zero_counts is not None else np.zeros(3)
            gain = cal.counts_per_radps if cal.counts_per_radps is not None else np.full(3, self.gyro_counts_per_radps)
            parts.append(zero + gain * np.asarray(gyro_radps, dtype=np.float64))
        counts = np.rint(np.hstack(parts))
        np.clip(counts, self.counts_min, self.counts_max, out=counts)
        return counts.astype(np.int16)


PAIR = BoardSpec(
    kind=BoardKind.PAIR,
    radio_code=2,
    part="2 × 3-axis analog accelerometer (±3 g) on the ATmega128 10-bit ADC",
    accelerometers=2,
    has_gyro=False,
    accel_range_g=NOMINAL_RANGE_G,
    gyro_range_dps=None,
    accel_counts_per_g=ADC_FULL_SCALE_COUNTS / (2 * NOMINAL_RANGE_G),
    gyro_counts_per_dps=None,
    bits=10,
    signed=False,
    sampling_hz=NOMINAL_SAMPLING_HZ,
    separation_m=0.10,
)
SINGLE = replace(
    PAIR,
    kind=BoardKind.SINGLE,
    radio_code=1,
    part="3-axis analog accelerometer (±3 g) on the ATmega128 10-bit ADC",
    accelerometers=1,
    separation_m=None,
)
IMU = BoardSpec(
    kind=BoardKind.IMU,
    radio_code=3,
    part="ST LSM6DSO 6-axis IMU (accelerometer ±16 g, gyroscope ±2000 °/s, 16 bit) on I²C",
    accelerometers=1,
    has_gyro=True,
    accel_range_g=16.0,
    gyro_range_dps=2000.0,
    accel_counts_per_g=1 / 0.488e-3,  # datasheet: 0.488 mg/LSB at ±16 g
    gyro_counts_per_dps=1 / 70e-3,  # datasheet: 70 mdps/LSB at ±2000 °/s
    bits=16,
    signed=True,
    sampling_hz=104.0,
)
BOARDS: dict[BoardKind, BoardSpec] = {spec.kind: spec for spec in (PAIR, SINGLE, IMU)}
BY_RADIO_CODE: dict[int, BoardSpec] = {spec.radio_code: spec for spec in BOARDS.values()}


def board_spec(kind: str | BoardKind) -> BoardSpec:
    """The spec of ``kind``; ValueError naming the known kinds otherwise."""
    try:
        return BOARDS[BoardKind(kind)]
    except ValueError:
        raise ValueError(f"unknown board kind {kind!r}; one of {', '.join(BoardKind)}") from None


def kind_of_calibration(calibration: Calibration) -> BoardKind:
    """The calibration's stated kind, else the accelerometer pair or single board by its channel count."""
    if calibration.kind:
        return BoardKind(calibration.kind)
    return BoardKind.PAIR if calibration.n_sensors == 2 else BoardKind.SINGLE
