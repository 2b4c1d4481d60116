"""Stage 1: raw counts to specific force in m/s², misalignment, clipping."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from carewatch.signal.boards import BoardSpec
from carewatch.signal.types import ADC_FULL_SCALE_COUNTS, DEFAULT_MOUNT, MOUNTS, Calibration

log = logging.getLogger(__name__)


def counts_to_mps2(counts: np.ndarray, calibration: Calibration) -> np.ndarray:
    """Convert ADC counts to specific force.

    Parameters
    ----------
    counts : ndarray, shape (n, n_sensors, 3)
        Raw ADC counts (any numeric dtype).
    calibration : Calibration
        Per-channel ``zero_counts`` and ``counts_per_mps2`` in the channel
        order a1x, a1y, a1z, a2x, a2y, a2z.

    Returns
    -------
    ndarray, shape (n, n_sensors, 3)
        Specific force in m/s², ``(counts - zero) / gain``.
    """
    n_sensors = counts.shape[1]
    zero = np.asarray(calibration.zero_counts, dtype=float)[: 3 * n_sensors].reshape(n_sensors, 3)
    gain = np.asarray(calibration.counts_per_mps2, dtype=float)[: 3 * n_sensors].reshape(n_sensors, 3)
    return (counts.astype(np.float64) - zero) / gain


def clipped_samples(counts: np.ndarray, rails: tuple[int, int] = (0, ADC_FULL_SCALE_COUNTS)) -> np.ndarray:
    """Samples where any channel sits on a rail of the board's range.

    Parameters
    ----------
    counts : ndarray, shape (n, n_sensors, 3)
    rails : (int, int)
        The lowest and highest count (default: the 10-bit ADC's 0 and 1023).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    flat = np.asarray(counts).reshape(len(counts), -1)
    if rails != (0, ADC_FULL_SCALE_COUNTS):
        return np.asarray(((flat <= rails[0]) | (flat >= rails[1])).any(axis=1))
    if flat.dtype == np.int16:
        # One subtraction and compare: 0 wraps to 65535, 1023 becomes 1022.
        shifted = (flat - np.int16(1)).view(np.uint16)
        return np.asarray((shifted >= ADC_FULL_SCALE_COUNTS - 1).any(axis=1))  # 2-D: an array, not np.bool
    return np.asarray(((flat <= 0) | (flat >= ADC_FULL_SCALE_COUNTS)).any(axis=1))


def compensate_misalignment(acc2_mps2: np.ndarray, misalignment_rad: float) -> np.ndarray:
    """Express sensor 2's reading in sensor 1's axes.

    Sensor 2's x/y axes are rotated by ``+misalignment_rad`` about z, so it
    reads ``Rz(-phi) f``; the board-frame force is ``Rz(phi)`` of the reading.

    Parameters
    ----------
    acc2_mps2 : ndarray, shape (n, 3)
    misalignment_rad : float

    Returns
    -------
    ndarray, shape (n, 3)
    """
    c, s = np.cos(misalignment_rad), np.sin(misalignment_rad)
    out = acc2_mps2.copy()
    out[:, 0] = c * acc2_mps2[:, 0] - s * acc2_mps2[:, 1]
    out[:, 1] = s * acc2_mps2[:, 0] + c * acc2_mps2[:, 1]
    return out


def _mount(doc: dict, version: int | None) -> str:
    mount = doc.get("mount", DEFAULT_MOUNT)
    if mount not in MOUNTS:
        log.warning("calibration v%s has mount %r; analysing as %s", version, mount, DEFAULT_MOUNT)
        return DEFAULT_MOUNT
    return mount


def _optional_array(doc: dict, name: str) -> np.ndarray | None:
    value = doc.get(name)
    return None if value is None else np.asarray(value, dtype=float)


def calibration_from_document(
    doc: dict | None, spec: BoardSpec, sampling_hz: float, separation_m: float | None, version: int | None = None
) -> Calibration:
    """The signal calibration of a stored document of a board of kind ``spec``, or the kind's nominal one."""
    if not doc:
        return replace(spec.nominal_calibration(sampling_hz=sampling_hz), separation_m=separation_m)
    return Calibration(
        zero_counts=np.asarray(doc["zero_counts"], dtype=float),
        counts_per_mps2=np.asarray(doc["counts_per_mps2"], dtype=float),
        misalignment_rad=float(doc.get("misalignment_rad", 0.0)),
        separation_m=doc.get("separation_m", separation_m),
        sampling_hz=float(doc.get("sampling_hz", sampling_hz)),
        source=f"db:v{version}" if version else "db",
        mount=_mount(doc, version),
        kind=doc.get("kind") or spec.kind.value,
        gyro_zero_counts=_optional_array(doc, "gyro_zero_counts"),
        counts_per_radps=_optional_array(doc, "counts_per_radps"),
    )
