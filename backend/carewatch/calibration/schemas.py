from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from carewatch.calibration.enums import SessionStatus
from carewatch.timebounds import BoundedDatetime

Orientation = Literal["+x", "-x", "+y", "-y", "+z", "-z"]
Mount = Literal["foot", "body"]


class CalibrationOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    device_id: int
    version: int
    effective_from: datetime
    created_at: datetime
    document: dict[str, Any]
    quality: dict[str, Any] | None
    note: str | None


class NewVersion(BaseModel):
    calibration: CalibrationOut
    requeued_windows: int


class Apply(BaseModel):
    effective_from: BoundedDatetime | None = Field(default=None, description="Default: now.")
    mount: Mount | None = Field(
        default=None,
        description=(
            "Where the board is worn: foot (a slipper, stride-level pipeline) or body (clothing). "
            "Default: the current version's (foot for a board never calibrated)."
        ),
    )
    requeue: bool = Field(default=False, description="Re-analyse windows recorded from effective_from on.")
    note: str | None = Field(default=None, max_length=500)


class RecentFrames(BaseModel):
    seconds: float = Field(default=5.0, strict=True, allow_inf_nan=False, ge=2.0, le=120.0)
    end_at: BoundedDatetime | None = Field(default=None, description="Default: the board's newest frame.")


class StillFromFrames(RecentFrames, Apply):
    up: Orientation = "+z"


class CaptureOut(BaseModel):
    mean_counts: list[float]
    std_counts: list[float]
    n_samples: int
    duration_s: float
    max_spread_mps2: float | None
    still: bool
    reason: str
    coverage: float = Field(default=1.0, description="Fraction of the span's sample instants whose frames arrived.")
    longest_gap_s: float = Field(default=0.0, description="Longest run of missing samples in the span, s.")
    verdict: Literal["still", "moved", "too_short", "long_gap", "low_coverage"] = Field(
        default="still", description="still, or moved (spread too large); captures with too few samples are refused."
    )
    source: dict[str, Any] = {}


class SessionOut(BaseModel):
    id: int
    device_id: int
    status: SessionStatus
    created_by: str
    created_at: datetime
    updated_at: datetime
    captures: dict[str, CaptureOut]
    remaining: list[str] = Field(description="Positions still to capture (or not still), in procedure order.")
    next: str | None = Field(description="The position to capture next.")
    instruction: str | None
    result: dict[str, Any] | None
    calibration_id: int | None


class FitIn(Apply):
    separation_m: float | None = Field(
        default=None,
        strict=True,
        allow_inf_nan=False,
        ge=0.01,
        le=1.0,
        description="Default: the board's (0.01 … 1 m).",
    )


class SeparationIn(BaseModel):
    start_at: BoundedDatetime
    end_at: BoundedDatetime
    apply: bool = Field(default=False, description="Store a new version with the estimated separation.")
    requeue: bool = False


class SeparationOut(BaseModel):
    separation_m: float | None
    samples: int
    r2: float | None
    calibration: CalibrationOut | None = None
    requeued_windows: int = 0


class Stillness(BaseModel):
    still: bool
    max_spread_mps2: float | None
    reason: str
    last_frame_at: datetime | None
    gravity_mps2: list[float] = Field(description="Mean acceleration per sensor and axis (current calibration).")
    coverage: float = Field(description="Fraction of the span's sample instants whose frames arrived (≥ 0.8).")
    longest_gap_s: float = Field(description="Longest run of missing samples in the span, s (≤ 1).")
    frames: int = Field(description="Frames that arrived in the span.")
