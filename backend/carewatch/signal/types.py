"""Plain data types shared by the readers, the simulator and the pipeline.

Conventions (also in ``docs/pipeline.md``):

* Board frame: sensor 1 sits at ``+d/2`` and sensor 2 at ``-d/2`` along the
  board's x axis, z is the board normal.  Sensor 2's x/y axes are rotated by
  ``+misalignment_rad`` about z relative to sensor 1's.
* Accelerometers read specific force: +9.81 m/s² on an axis pointing up
  when still.
* ``a = (counts - zero_counts) / counts_per_mps2`` per channel, channels in
  the order a1x, a1y, a1z, a2x, a2y, a2z.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STANDARD_GRAVITY_MPS2 = 9.80665
ADC_FULL_SCALE_COUNTS = 1023
NOMINAL_RANGE_G = 3.0
NOMINAL_SAMPLING_HZ = 162.0
UNITS = ("counts", "mps2", "g")
MOUNTS = ("foot", "body")
"""Where the board is worn: ``foot`` (in a slipper: stride-level pipeline) or ``body`` (clothing: rigid-board pipeline)."""
DEFAULT_MOUNT = "foot"


@dataclass(frozen=True)
class Calibration:
    """Per-channel offset/gain, misalignment and geometry of one board."""

    zero_counts: np.ndarray
    counts_per_mps2: np.ndarray
    misalignment_rad: float = 0.0
    separation_m: float | None = None
    sampling_hz: float = NOMINAL_SAMPLING_HZ
    source: str = "file"
    mount: str = DEFAULT_MOUNT
    kind: str | None = None
    """The board kind (:class:`carewatch.signal.boards.BoardKind`); None: the pair or single board by channel count."""
    gyro_zero_counts: np.ndarray | None = None
    """IMU board: the gyroscope's offset per axis, counts (the pipelines also track it in rests)."""
    counts_per_radps: np.ndarray | None = None
    """IMU board: the gyroscope's sensitivity per axis, counts per rad/s."""

    @property
    def n_sensors(self) -> int:
        return len(self.zero_counts) // 3

    @classmethod
    def nominal(
        cls,
        n_sensors: int = 2,
        sampling_hz: float = NOMINAL_SAMPLING_HZ,
        separation_m: float | None = None,
        mount: str = DEFAULT_MOUNT,
    ) -> Calibration:
        """Datasheet values: ±3 g spread over the 10-bit range 0..1023."""
        gain = ADC_FULL_SCALE_COUNTS / (2 * NOMINAL_RANGE_G * STANDARD_GRAVITY_MPS2)
        n = 3 * n_sensors
        return cls(
            zero_counts=np.full(n, ADC_FULL_SCALE_COUNTS / 2),
            counts_per_mps2=np.full(n, gain),
            misalignment_rad=0.0,
            separation_m=separation_m,
            sampling_hz=sampling_hz,
            source="nominal",
            mount=mount,
        )

    def to_json(self) -> dict:
        doc = {
            "zero_counts": [float(v) for v in self.zero_counts],
            "counts_per_mps2": [float(v) for v in self.counts_per_mps2],
            "misalignment_rad": float(self.misalignment_rad),
            "separation_m": None if self.separation_m is None else float(self.separation_m),
            "sampling_hz": float(self.sampling_hz),
            "mount": self.mount,
        }
        if self.kind is not None:
            doc["kind"] = self.kind
        if self.gyro_zero_counts is not None:
            doc["gyro_zero_counts"] = [float(v) for v in self.gyro_zero_counts]
        if self.counts_per_radps is not None:
            doc["counts_per_radps"] = [float(v) for v in self.counts_per_radps]
        return doc


@dataclass
class Recording:
    """Equidistant samples of one board.

    ``samples`` has shape ``(n, n_sensors, 3)`` in ``units``; ``t`` is in
    seconds.  ``separation_m`` is known only for some sources (SisFall: none).
    ``gyro_radps`` (shape ``(n, 3)``, rad/s, board frame) is present for IMU
    boards (accelerometer + gyroscope) and SisFall.
    """

    t: np.ndarray
    samples: np.ndarray
    units: str
    sampling_hz: float
    source: str = ""
    separation_m: float | None = None
    meta: dict = field(default_factory=dict)
    gyro_radps: np.ndarray | None = None

    @property
    def n_sensors(self) -> int:
        return int(self.samples.shape[1])

    @property
    def duration_s(self) -> float:
        return len(self.t) / self.sampling_hz
