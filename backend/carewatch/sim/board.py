"""The board's hardware: sensor errors, ADC and the admin's calibration.

``counts = zero_counts + counts_per_mps2 * (f + noise)``, rounded and clipped
to the 10-bit range 0..1023 (±3 g nominal).  Sensor 2's x/y axes are rotated
by ``+misalignment_rad`` about z relative to sensor 1's, so it reads
``Rz(-phi) f_2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from carewatch.signal.types import ADC_FULL_SCALE_COUNTS, Calibration

ZERO_SPREAD_COUNTS = 8.0
GAIN_SPREAD = 0.02
MISALIGNMENT_SPREAD_RAD = 0.02
NOISE_MPS2 = 0.025
CAL_ZERO_ERROR_COUNTS = 0.3
CAL_GAIN_ERROR = 0.002
CAL_MISALIGNMENT_ERROR_RAD = 0.003


@dataclass(frozen=True)
class BoardErrors:
    """True per-channel ADC parameters of one board (channels a1x..a2z)."""

    zero_counts: np.ndarray
    counts_per_mps2: np.ndarray
    misalignment_rad: float
    noise_mps2: float

    @classmethod
    def ideal(cls, n_sensors: int) -> BoardErrors:
        """Datasheet values, perfectly aligned, no noise."""
        nominal = Calibration.nominal(n_sensors)
        return cls(nominal.zero_counts, nominal.counts_per_mps2, 0.0, 0.0)

    @classmethod
    def draw(cls, n_sensors: int, rng: np.random.Generator) -> BoardErrors:
        """Random manufacturing errors around the datasheet values."""
        nominal = Calibration.nominal(n_sensors)
        n = 3 * n_sensors
        zero = nominal.zero_counts + rng.normal(0.0, ZERO_SPREAD_COUNTS, n)
        gain = nominal.counts_per_mps2 * (1.0 + rng.normal(0.0, GAIN_SPREAD, n))
        phi = float(rng.normal(0.0, MISALIGNMENT_SPREAD_RAD)) if n_sensors == 2 else 0.0
        return cls(zero, gain, phi, NOISE_MPS2)

    def to_counts(self, force_mps2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """ADC counts (int16, 0..1023) for specific force (n, n_sensors, 3) in m/s²."""
        reading = force_mps2.copy()
        if reading.shape[1] == 2:
            c, s = np.cos(self.misalignment_rad), np.sin(self.misalignment_rad)
            fx, fy = force_mps2[:, 1, 0], force_mps2[:, 1, 1]
            reading[:, 1, 0] = c * fx + s * fy
            reading[:, 1, 1] = -s * fx + c * fy
        flat = reading.reshape(len(reading), -1)
        if self.noise_mps2:
            flat += rng.normal(0.0, self.noise_mps2, flat.shape)
        counts = np.rint(self.zero_counts + self.counts_per_mps2 * flat)
        np.clip(counts, 0, ADC_FULL_SCALE_COUNTS, out=counts)
        return counts.astype(np.int16).reshape(reading.shape)

    def calibration(self, rng: np.random.Generator, separation_m: float | None, sampling_hz: float) -> Calibration:
        """What an admin's calibration measures: true values plus small errors."""
        n = len(self.zero_counts)
        phi = self.misalignment_rad
        if n == 6:
            phi += float(rng.normal(0.0, CAL_MISALIGNMENT_ERROR_RAD))
        return Calibration(
            zero_counts=self.zero_counts + rng.normal(0.0, CAL_ZERO_ERROR_COUNTS, n),
            counts_per_mps2=self.counts_per_mps2 * (1.0 + rng.normal(0.0, CAL_GAIN_ERROR, n)),
            misalignment_rad=phi,
            separation_m=separation_m,
            sampling_hz=sampling_hz,
            source="file",
            mount="body",
        )
