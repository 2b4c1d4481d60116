"""What the analysis reports: bouts, falls, the travel pattern and the noise report.

Frozen dataclasses built by the stages (``bouts``, ``patterns``, ``falls``,
``noise``) and carried by :class:`~carewatch.signal.pipeline.AnalysisResult`;
consumers read attributes.  Where a document needs a dict (RESULT.json, the
worker's rows for the store, a benchmark's JSON), ``as_dict()`` gives the
keys and values of that document.  Times are seconds (``t0_s`` plus the
offset in the recording, epoch seconds in the worker); units as the names say.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class BoutPath:
    """A bout's trajectory, decimated (to about 4 Hz by the pipeline).

    Attributes
    ----------
    t_s : tuple of float
        Sample times, s (rounded to 1 ms).
    x_m, y_m : tuple of float
        Horizontal position in the world frame, m (rounded to 0.1 mm); only
        the shape is reliable, the absolute position drifts.
    """

    t_s: tuple[float, ...]
    x_m: tuple[float, ...]
    y_m: tuple[float, ...]

    def as_dict(self) -> dict[str, list[float]]:
        """``{"t": [...], "x": [...], "y": [...]}``, as stored in ``bouts.path``."""
        return {"t": list(self.t_s), "x": list(self.x_m), "y": list(self.y_m)}


@dataclass(frozen=True)
class Bout:
    """A bout of movement between two rests, with its travel pattern.

    Attributes
    ----------
    start_s, end_s : float
        Start and end, s (half-open: the first still sample after the bout).
    mean_speed_mps : float
        ``distance_m`` over the bout's duration, m/s.
    distance_m : float
        Distance travelled (the integral of the horizontal speed), m.
    path : BoutPath or None
        The decimated trajectory; None where the board cannot see heading
        (``heading_source`` ``none``): a path drawn from it would be noise.
    pattern : str or None
        Travel pattern of the path, one of
        :data:`carewatch.signal.patterns.PATTERNS`; None without a path.
    confidence : float or None
        Confidence of ``pattern``, 0..1; None without a pattern.
    heading_source : str
        Where the path's heading came from, a
        :class:`carewatch.signal.boards.HeadingSource`: ``gyro``, ``pair`` or ``none``.
    """

    start_s: float
    end_s: float
    mean_speed_mps: float
    distance_m: float
    path: BoutPath | None
    pattern: str | None
    confidence: float | None
    heading_source: str = "pair"

    @property
    def duration_s(self) -> float:
        """``end_s - start_s``, s."""
        return self.end_s - self.start_s

    def as_dict(self) -> dict[str, Any]:
        """The bout of RESULT.json: ``start``, ``end``, ``mean_speed``, ``distance_m``, ``path``, ``pattern``,
        ``confidence``, ``heading_source``."""
        return {
            "start": self.start_s,
            "end": self.end_s,
            "mean_speed": self.mean_speed_mps,
            "distance_m": self.distance_m,
            "path": None if self.path is None else self.path.as_dict(),
            "pattern": self.pattern,
            "confidence": self.confidence,
            "heading_source": self.heading_source,
        }


@dataclass(frozen=True)
class FallEvent:
    """A fall, as :class:`~carewatch.signal.falls.FallDetector` reports it.

    Attributes
    ----------
    t_s : float
        Time of the impact (its largest sample), s: from the first sample of
        the detector's input, or ``t0_s`` plus that in a pipeline's result.
    peak_g : float
        Peak of the specific-force magnitude |a| at the impact, g.
    rule : str
        The rule that reported it, one of :data:`carewatch.signal.falls.RULES`.
    orientation_change_deg : float
        Angle between the gravity direction before (the most upright
        sub-window) and after the impact, °.
    tilt_before_deg, tilt_after_deg : float
        Tilt from the upright direction before and after the impact, °.
    lying_fraction : float
        Share of the after-window's sub-windows tilted as lying, 0..1.
    still_after_s : float
        Length of the stillness window observed after the impact, s (shorter
        than the detector's ``still_after_s`` when the recording ends early).
    activity_after_g : float
        Activity (root of the summed per-axis variances of the specific
        force) in the stillness window, g.
    kind : str
        The event's type: ``fall``.
    """

    t_s: float
    peak_g: float
    rule: str
    orientation_change_deg: float
    tilt_before_deg: float
    tilt_after_deg: float
    lying_fraction: float
    still_after_s: float
    activity_after_g: float
    kind: str = "fall"

    def as_dict(self) -> dict[str, Any]:
        """The event of RESULT.json: ``type``, ``t`` and the evidence (the fields of the same names)."""
        return {"type": self.kind, "t": self.t_s, **self.evidence()}

    def evidence(self) -> dict[str, Any]:
        """What the fall was judged on: every field but the type and the time, under its own name."""
        return {
            "peak_g": self.peak_g,
            "rule": self.rule,
            "orientation_change_deg": self.orientation_change_deg,
            "tilt_before_deg": self.tilt_before_deg,
            "tilt_after_deg": self.tilt_after_deg,
            "lying_fraction": self.lying_fraction,
            "still_after_s": self.still_after_s,
            "activity_after_g": self.activity_after_g,
        }


@dataclass(frozen=True)
class PatternSummary:
    """The travel pattern of a whole recording (or window) from its bouts.

    Attributes
    ----------
    label : str
        One of :data:`carewatch.signal.patterns.PATTERNS`.
    confidence : float or None
        Share of the bout time with this label times the mean confidence of
        those bouts, 0..1; None for ``unknown``.
    heading_source : str
        Where the heading of the bouts came from (``gyro``, ``pair`` or ``none``).
    reason : str or None
        Why the label is ``unknown``, in plain words (e.g. the board cannot see heading).
    """

    label: str
    confidence: float | None
    heading_source: str = "pair"
    reason: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """``{"label", "confidence", "heading_source", "reason"}``."""
        return {
            "label": self.label,
            "confidence": self.confidence,
            "heading_source": self.heading_source,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class AxisValues:
    """One value per board axis.

    Attributes
    ----------
    x, y, z : float
        The value of each axis, in the unit of the field holding it.
    """

    x: float
    y: float
    z: float

    def as_dict(self) -> dict[str, float]:
        """``{"x": ..., "y": ..., "z": ...}``."""
        return {"x": self.x, "y": self.y, "z": self.z}


@dataclass(frozen=True)
class NoiseReport:
    """Noise of each sensor at rest and what averaging the two buys (stage 2).

    Attributes
    ----------
    rest_samples : int
        Samples of rest the figures come from (0: no figures).
    noise_rms_mps2 : tuple of AxisValues
        Per sensor (sensor 1 first), the rms deviation from the rest-run
        mean per axis, m/s²; empty without rest samples.
    cross_correlation : AxisValues or None
        Two sensors: correlation of their noise per axis (-1..1); else None.
    variance_ratio_average_vs_single : AxisValues or None
        Two sensors: noise variance of their average over the mean variance
        of one sensor, per axis (0.5 for independent noise); else None.
    """

    rest_samples: int
    noise_rms_mps2: tuple[AxisValues, ...] = ()
    cross_correlation: AxisValues | None = None
    variance_ratio_average_vs_single: AxisValues | None = None

    def as_dict(self) -> dict[str, Any]:
        """The noise report of RESULT.json (and ``window_results.noise``): ``rest_samples``, then, with rest
        samples, ``noise_rms_mps2`` by ``sensor1``, ``sensor2``… and for two sensors ``cross_correlation`` and
        ``variance_ratio_average_vs_single``, each by axis."""
        report: dict[str, Any] = {"rest_samples": self.rest_samples}
        if not self.rest_samples:
            return report
        report["noise_rms_mps2"] = {f"sensor{i + 1}": rms.as_dict() for i, rms in enumerate(self.noise_rms_mps2)}
        if self.cross_correlation is not None:
            report["cross_correlation"] = self.cross_correlation.as_dict()
        if self.variance_ratio_average_vs_single is not None:
            report["variance_ratio_average_vs_single"] = self.variance_ratio_average_vs_single.as_dict()
        return report
