"""Fitting a board's calibration from recordings an admin makes.

* :func:`capture_still` - statistics of a capture and whether the board was
  really still during it (from the samples that arrived, when enough of
  them cover the span: :data:`MIN_COVERAGE`, :data:`MAX_GAP_S`).
* :func:`fit_offsets_from_still` - offsets from one still capture with a known
  axis up, gains kept from a prior calibration.
* :func:`fit_six_position` - the six-position procedure (each axis up and
  down): offsets and gains of every channel, the misalignment of sensor 2,
  and residuals.
* :func:`estimate_separation` - the sensor separation from any recording with
  turns about the board normal: the tangential term ``a1y - a2y = alpha*d``
  integrates to ``omega*d`` and the centripetal term is
  ``a1x - a2x = -omega**2 * d``, so ``d = -(∫(a1y - a2y)dt)² / (a1x - a2x)``.

All work on raw counts of shape (n, n_sensors, 3), channel order a1x..a2z.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from carewatch.errors import InputError
from carewatch.signal.boards import BoardSpec, board_spec, kind_of_calibration
from carewatch.signal.types import ADC_FULL_SCALE_COUNTS, NOMINAL_RANGE_G, STANDARD_GRAVITY_MPS2, Calibration
from carewatch.signal.windows import moving_std, runs, window_samples

ORIENTATIONS = ("+x", "-x", "+y", "-y", "+z", "-z")
"""Which board axis points up in each of the six positions."""


MIN_COVERAGE = 0.8
"""Least fraction of a capture's sample instants whose frames must have arrived."""
MAX_GAP_S = 1.0
"""Longest run of missing samples a capture may contain, s."""
DATA_VERDICTS = ("too_short", "long_gap", "low_coverage")
"""Verdicts of a capture whose samples cannot say whether the board was still (as opposed to ``moved``)."""


@dataclass(frozen=True)
class StillCapture:
    """A capture's per-channel mean and spread, and whether it was still.

    ``verdict`` is ``still``, ``moved`` (the spread was too large) or one of
    :data:`DATA_VERDICTS` (too few samples arrived to judge); ``reason``
    says why in words when it is not ``still``.  ``duration_s`` is the span
    the capture covers, ``coverage`` the fraction of its sample instants that
    arrived and ``longest_gap_s`` its longest run of missing samples.
    """

    mean_counts: np.ndarray
    std_counts: np.ndarray
    n_samples: int
    duration_s: float
    max_spread_mps2: float
    still: bool
    reason: str = ""
    coverage: float = 1.0
    longest_gap_s: float = 0.0
    verdict: str = "still"

    def to_json(self) -> dict:
        return {
            "mean_counts": [float(v) for v in self.mean_counts],
            "std_counts": [float(v) for v in self.std_counts],
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "max_spread_mps2": self.max_spread_mps2,
            "still": self.still,
            "reason": self.reason,
            "coverage": self.coverage,
            "longest_gap_s": self.longest_gap_s,
            "verdict": self.verdict,
        }


def capture_still(
    counts: np.ndarray,
    sampling_hz: float,
    *,
    index: np.ndarray | None = None,
    span_samples: int | None = None,
    prior: Calibration | None = None,
    max_spread_mps2: float = 0.1,
    min_duration_s: float = 2.0,
    window_s: float = 0.5,
    min_coverage: float = MIN_COVERAGE,
    max_gap_s: float = MAX_GAP_S,
) -> StillCapture:
    """Summarise a capture and check it is really still.

    A capture may miss samples (radio frames that never arrived): a gap is
    missing samples, not movement, so the means and the spread are those of
    the samples that arrived.  It is judged only when enough of them cover
    the span: at least ``min_coverage`` of its sample instants, and no run of
    missing samples longer than ``max_gap_s`` (the spread of the samples
    either side of a gap still shows a board turned during it).

    Parameters
    ----------
    counts : ndarray, shape (n, n_sensors, 3)
        The samples that arrived, in time order.
    sampling_hz : float
    index : ndarray of int, shape (n,), optional
        Sample instant of each row counted from the first instant of the
        span (increasing); default ``0 .. n-1`` (nothing missing).
    span_samples : int, optional
        Sample instants in the span; default ``index[-1] + 1``.
    prior : Calibration, optional
        Gains used to express the spread in m/s² (nominal when absent).
    max_spread_mps2 : float
        Largest moving standard deviation of any channel, m/s²; a hand
        holding the board, or a bump, exceeds it.
    min_duration_s : float
        Shortest span accepted, s.
    window_s : float
        Window of the moving standard deviation, s (over the samples that arrived).
    min_coverage : float
        Least fraction of the span's sample instants that must have arrived.
    max_gap_s : float
        Longest run of missing samples accepted, s.
    """
    n_sensors = counts.shape[1]
    prior = prior or Calibration.nominal(n_sensors, sampling_hz)
    flat = counts.reshape(len(counts), -1).astype(np.float64)
    n = len(flat)
    index = np.arange(n) if index is None else np.asarray(index, dtype=np.int64)
    if len(index) != n or np.any(np.diff(index) <= 0) or (n and index[0] < 0):
        raise ValueError("index must be increasing, non-negative and one per sample")
    span = int(span_samples) if span_samples is not None else (int(index[-1]) + 1 if n else 0)
    if n and index[-1] >= span:
        raise ValueError("index beyond the span")
    gain = np.asarray(prior.counts_per_mps2, dtype=float)[: flat.shape[1]]
    duration_s = span / sampling_hz
    coverage = n / span if span else 0.0
    longest_gap_s = float(np.diff(np.concatenate([[-1], index, [span]])).max() - 1) / sampling_hz
    spread = float((moving_std(flat, window_samples(window_s, sampling_hz)) / gain).max()) if n >= 2 else float("nan")
    last = f"the last {duration_s:.3g} s"
    if n < 2:
        verdict, reason = "too_short", f"fewer than two samples in {last}"
    elif duration_s < min_duration_s:
        verdict, reason = "too_short", f"capture of {duration_s:.1f} s is shorter than {min_duration_s:g} s"
    elif longest_gap_s > max_gap_s:
        verdict = "long_gap"
        reason = f"no samples for {longest_gap_s:.1f} s of {last} (a radio gap; at most {max_gap_s:g} s allowed)"
    elif coverage < min_coverage:
        verdict = "low_coverage"
        reason = (
            f"only {100 * coverage:.0f} % of the samples of {last} arrived (at least {100 * min_coverage:.0f} % needed)"
        )
    elif spread > max_spread_mps2:
        verdict, reason = "moved", f"the board moved: spread {spread:.3f} m/s² > {max_spread_mps2:g} m/s²"
    else:
        verdict, reason = "still", ""
    return StillCapture(
        mean_counts=flat.mean(axis=0) if n else np.full(flat.shape[1], np.nan),
        std_counts=flat.std(axis=0) if n else np.full(flat.shape[1], np.nan),
        n_samples=n,
        duration_s=duration_s,
        max_spread_mps2=spread,
        still=verdict == "still",
        reason=reason,
        coverage=coverage,
        longest_gap_s=longest_gap_s,
        verdict=verdict,
    )


def _axis_vector(orientation: str) -> np.ndarray:
    if orientation not in ORIENTATIONS:
        raise ValueError(f"unknown orientation {orientation!r}; one of {', '.join(ORIENTATIONS)}")
    vector = np.zeros(3)
    vector["xyz".index(orientation[1])] = 1.0 if orientation[0] == "+" else -1.0
    return vector


def fit_offsets_from_still(capture: StillCapture, up: str, prior: Calibration) -> Calibration:
    """Offsets from one still capture with board axis ``up`` pointing up.

    The up axis reads ``+g``, the others zero; gains and geometry come from
    ``prior`` (a full six-position calibration or the nominal values).
    """
    n = len(capture.mean_counts)
    gain = np.asarray(prior.counts_per_mps2, dtype=float)[:n]
    expected = np.tile(_axis_vector(up) * STANDARD_GRAVITY_MPS2, n // 3)
    return Calibration(
        zero_counts=capture.mean_counts - gain * expected,
        counts_per_mps2=gain.copy(),
        misalignment_rad=prior.misalignment_rad,
        separation_m=prior.separation_m,
        sampling_hz=prior.sampling_hz,
        source="file",
    )


# --- plausibility of a fitted calibration (issue 12, item 9) ----------------------------------------
#
# The board: ±3 g parts with a ratiometric analog output read by a 10-bit ADC whose reference is the
# parts' supply, so 0 … 1023 spans −3 g … +3 g: mid-scale (zero g) is 511.5 counts, 1 g is
# 1023 / 6 = 170.5 counts, the nominal gain 1023 / (6 · 9.80665) = 17.39 counts per m/s².
#
# * Offsets.  A part's zero-g output deviates from mid-supply by its initial offset (a few hundred mg at
#   most for ±3 g MEMS parts) plus temperature drift (~1 mg/K: ±0.03 g over a 15 … 45 °C board) and the
#   ADC's offset error (a few LSB, ~0.02 g); ratiometric reading cancels supply variation.  Everything a
#   working board shows stays well inside 0.5 g (85 counts) of mid-scale.  The typical mistake is a
#   capture with another axis up than claimed: it puts the offset a whole 1 g (170.5 counts) off, or
#   0.3 g for a board tilted 45° — so the bound, 0.5 g, lies halfway between the worst real part and
#   a wrong axis, and refuses "z offset 341.5 counts" (−1 g).
# * Gains.  Ratiometric parts specify sensitivity within about ±10 % (part to part and over
#   temperature); ±20 % of nominal leaves room for that twice and refuses fits from a mislabelled or
#   moving position, a sign flip or a unit mix-up (counts per g instead of per m/s²: ×9.8).
MID_SCALE_COUNTS = ADC_FULL_SCALE_COUNTS / 2
COUNTS_PER_G = ADC_FULL_SCALE_COUNTS / (2 * NOMINAL_RANGE_G)
NOMINAL_GAIN = COUNTS_PER_G / STANDARD_GRAVITY_MPS2
MAX_OFFSET_G = 0.5
MAX_OFFSET_COUNTS = MAX_OFFSET_G * COUNTS_PER_G
MAX_GAIN_ERROR = 0.20


def check_plausible(cal: Calibration) -> None:
    """Refuse a calibration a working board of its kind cannot have.

    InputError names the first implausible channel as its field (``zero_counts.a1z``,
    ``counts_per_mps2.a2x``, ``counts_per_radps.gz``) and every implausible channel with its value in the
    message.  The bounds are those above, around the kind's own mid-scale and sensitivity
    (:mod:`carewatch.signal.boards`): the IMU board's digital part reads 0 counts at 0 g and 2048 counts per g.
    """
    spec = board_spec(kind_of_calibration(cal))
    zero = np.asarray(cal.zero_counts, dtype=float)
    gain = np.asarray(cal.counts_per_mps2, dtype=float)
    if zero.shape != gain.shape or len(zero) != 3 * spec.accelerometers:
        raise InputError(
            f"a {spec.kind} board needs {3 * spec.accelerometers} offsets and gains, got {len(zero)}",
            field="calibration",
        )
    names = spec.channel_names
    mid, per_g, nominal = spec.accel_zero_counts, spec.accel_counts_per_g, spec.accel_counts_per_mps2
    max_offset = MAX_OFFSET_G * per_g
    offsets = [(names[i], z) for i, z in enumerate(zero) if not np.isfinite(z) or abs(z - mid) > max_offset]
    if offsets:
        listed = ", ".join(f"{name} {z:.1f} counts ({(z - mid) / per_g:+.2f} g)" for name, z in offsets)
        raise InputError(
            f"implausible offsets: {listed} from zero g at {mid:g} counts; a working {spec.kind} board stays "
            f"within ±{MAX_OFFSET_G} g ({max_offset:.1f} counts): was another axis up than the capture says?",
            field=f"zero_counts.{offsets[0][0]}",
        )
    gains = [(names[i], g) for i, g in enumerate(gain) if not np.isfinite(g) or abs(g / nominal - 1) > MAX_GAIN_ERROR]
    if gains:
        listed = ", ".join(f"{name} {g:.3f} ({100 * (g / nominal - 1):+.0f} %)" for name, g in gains)
        raise InputError(
            f"implausible gains (counts per m/s²): {listed} from nominal {nominal:.3f}; a working {spec.kind} board "
            f"stays within ±{100 * MAX_GAIN_ERROR:.0f} %",
            field=f"counts_per_mps2.{gains[0][0]}",
        )
    _check_gyro(cal, spec)
    if not np.isfinite(cal.misalignment_rad) or abs(cal.misalignment_rad) > np.pi:
        raise InputError(f"misalignment {cal.misalignment_rad} rad outside ±π", field="misalignment_rad")
    if cal.separation_m is not None and not (np.isfinite(cal.separation_m) and 0.01 <= cal.separation_m <= 1.0):
        raise InputError(f"separation {cal.separation_m} m outside 0.01 … 1 m", field="separation_m")
    if not (np.isfinite(cal.sampling_hz) and 1.0 <= cal.sampling_hz <= 2000.0):
        raise InputError(f"sampling rate {cal.sampling_hz} Hz outside 1 … 2000 Hz", field="sampling_hz")


@dataclass
class SixPositionFit:
    """Result of :func:`fit_six_position`."""

    calibration: Calibration
    residuals: dict = field(default_factory=dict)
    max_residual_mps2: float = 0.0

    def to_json(self) -> dict:
        return {
            "calibration": self.calibration.to_json(),
            "residuals": self.residuals,
            "max_residual_mps2": self.max_residual_mps2,
        }


MAX_GYRO_OFFSET_DPS = 10.0
"""A MEMS gyroscope's zero-rate level: ±1 °/s typical for the LSM6DSO, a few °/s after soldering; 10 °/s is broken."""


def _check_gyro(cal: Calibration, spec: BoardSpec) -> None:
    if not spec.has_gyro:
        if cal.gyro_zero_counts is not None or cal.counts_per_radps is not None:
            raise InputError(f"a {spec.kind} board has no gyroscope", field="gyro_zero_counts")
        return
    names = spec.channel_names[3:]
    nominal = spec.gyro_counts_per_radps
    assert nominal is not None and spec.gyro_counts_per_dps is not None  # a spec with a gyroscope has both
    if cal.counts_per_radps is not None:
        gain = np.asarray(cal.counts_per_radps, dtype=float)
        bad = [(names[i], g) for i, g in enumerate(gain) if not np.isfinite(g) or abs(g / nominal - 1) > MAX_GAIN_ERROR]
        if len(gain) != 3 or bad:
            raise InputError(
                f"implausible gyroscope sensitivity: {gain.tolist()} counts per rad/s, nominal {nominal:.1f} "
                f"(within ±{100 * MAX_GAIN_ERROR:.0f} %)",
                field=f"counts_per_radps.{bad[0][0] if bad else 'gx'}",
            )
    if cal.gyro_zero_counts is not None:
        zero = np.asarray(cal.gyro_zero_counts, dtype=float)
        limit = MAX_GYRO_OFFSET_DPS * spec.gyro_counts_per_dps
        bad = [(names[i], z) for i, z in enumerate(zero) if not np.isfinite(z) or abs(z) > limit]
        if len(zero) != 3 or bad:
            raise InputError(
                f"implausible gyroscope offsets: {zero.tolist()} counts; a working part stays within "
                f"±{MAX_GYRO_OFFSET_DPS:g} °/s ({limit:.0f} counts)",
                field=f"gyro_zero_counts.{bad[0][0] if bad else 'gx'}",
            )


def fit_six_position(
    captures: dict[str, StillCapture],
    sampling_hz: float,
    separation_m: float | None = None,
) -> SixPositionFit:
    """Offsets, gains and misalignment from the six still positions.

    For each channel the capture with its axis up reads ``zero + gain*g`` and
    the one with it down ``zero - gain*g``.  Sensor 2's misalignment is the
    mean angle between the two sensors' horizontal-plane readings in the
    four x/y positions.  Residuals per position and sensor: ``|a| - g`` and
    the off-axis reading (how far the board was from axis-up on the table).

    Parameters
    ----------
    captures : dict
        One :class:`StillCapture` per orientation in :data:`ORIENTATIONS`.
    sampling_hz : float
    separation_m : float, optional
        Kept in the calibration as given (see :func:`estimate_separation`).
    """
    missing = [o for o in ORIENTATIONS if o not in captures]
    if missing:
        raise ValueError(f"missing positions: {', '.join(missing)}")
    moving = [o for o in ORIENTATIONS if not captures[o].still]
    if moving:
        raise ValueError(f"positions not still: {', '.join(moving)}")
    n = len(captures["+x"].mean_counts)
    n_sensors = n // 3
    zero = np.empty(n)
    gain = np.empty(n)
    for channel in range(n):
        axis = "xyz"[channel % 3]
        up, down = captures[f"+{axis}"].mean_counts[channel], captures[f"-{axis}"].mean_counts[channel]
        zero[channel] = (up + down) / 2
        gain[channel] = (up - down) / (2 * STANDARD_GRAVITY_MPS2)
    if np.any(gain <= 0):
        raise ValueError("a channel reads less with its axis up than down: axis labels or wiring swapped")

    def acc(orientation: str) -> np.ndarray:
        return ((captures[orientation].mean_counts - zero) / gain).reshape(n_sensors, 3)

    misalignment = 0.0
    if n_sensors == 2:
        angles = []
        for orientation in ("+x", "-x", "+y", "-y"):
            a = acc(orientation)
            angles.append(np.arctan2(a[0, 1], a[0, 0]) - np.arctan2(a[1, 1], a[1, 0]))
        misalignment = float(np.angle(np.mean(np.exp(1j * np.array(angles)))))
    residuals = {}
    worst = 0.0
    for orientation in ORIENTATIONS:
        a = acc(orientation)
        axis_index = "xyz".index(orientation[1])
        per_sensor = {}
        for s in range(n_sensors):
            magnitude_error = float(np.linalg.norm(a[s]) - STANDARD_GRAVITY_MPS2)
            off_axis = float(np.linalg.norm(np.delete(a[s], axis_index)))
            per_sensor[f"sensor{s + 1}"] = {"magnitude_error_mps2": magnitude_error, "off_axis_mps2": off_axis}
            worst = max(worst, abs(magnitude_error))
        residuals[orientation] = per_sensor
    calibration = Calibration(
        zero_counts=zero,
        counts_per_mps2=gain,
        misalignment_rad=misalignment,
        separation_m=separation_m,
        sampling_hz=sampling_hz,
        source="file",
    )
    return SixPositionFit(calibration, residuals, worst)


def estimate_separation(
    counts: np.ndarray,
    calibration: Calibration,
    sampling_hz: float,
    *,
    min_rate_radps: float = 1.5,
    nominal_separation_m: float = 0.1,
) -> dict:
    """Sensor separation from turns about the board normal, m.

    Between rests (no rotation, so the angular rate is zero) the integral of
    the tangential difference ``W = ∫(a1y - a2y) dt = omega*d``; the
    centripetal difference is ``a1x - a2x = -omega**2 * d = -W**2 / d``.
    ``1/d`` is the least-squares slope of ``-(a1x - a2x)`` on ``W**2`` over
    the samples turning faster than ``min_rate_radps`` (judged with
    ``nominal_separation_m``).  Turn the board on a table, or record
    someone turning on the spot, for a few seconds.

    Returns
    -------
    dict
        ``separation_m`` (None when there were no usable turns),
        ``samples`` used and ``r2`` of the fit.
    """
    from carewatch.signal.calibration import compensate_misalignment, counts_to_mps2
    from carewatch.signal.stillness import StillnessDetector

    acc = counts_to_mps2(counts, calibration)
    acc[:, 1] = compensate_misalignment(acc[:, 1], calibration.misalignment_rad)
    diff = acc[:, 0] - acc[:, 1]
    detector = StillnessDetector().detect(acc.mean(axis=1), sampling_hz, diff)
    rest = detector.constant_velocity_ & detector.no_rotation_
    if not rest.any():
        return {"separation_m": None, "samples": 0, "r2": None}
    reference = np.median(diff[rest], axis=0)
    tangential, centripetal = (diff - reference)[:, 1], -(diff - reference)[:, 0]
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    for start, stop in _gaps_between(runs(rest), len(diff)):
        w = np.cumsum(tangential[start:stop]) / sampling_hz
        w -= np.linspace(0.0, w[-1], len(w))  # the rate is zero at both rests
        fast = np.abs(w) > min_rate_radps * nominal_separation_m
        xs.append(w[fast] ** 2)
        ys.append(centripetal[start:stop][fast])
    x, y = np.concatenate(xs) if xs else np.zeros(0), np.concatenate(ys) if ys else np.zeros(0)
    if len(x) < 0.2 * sampling_hz:
        return {"separation_m": None, "samples": int(len(x)), "r2": None}
    inverse = float(x @ y / (x @ x))
    fitted = inverse * x
    r2 = 1.0 - float(np.sum((y - fitted) ** 2) / np.sum((y - y.mean()) ** 2))
    return {"separation_m": (1.0 / inverse) if inverse > 0 else None, "samples": int(len(x)), "r2": r2}


def _gaps_between(rest_runs: np.ndarray, n: int) -> list[tuple[int, int]]:
    return [(int(a[1]), int(b[0])) for a, b in itertools.pairwise(rest_runs) if b[0] - a[1] > 1]
