from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from carewatch import names
from carewatch.signal.boards import BoardKind, BoardSpec, HeadingSource, board_spec
from carewatch.timebounds import BoundedDatetime

# Physically plausible board figures (issue 12, item 9): JSON numbers only (``true`` is not 1), finite.
SeparationM = Annotated[
    float,
    Field(
        strict=True,
        allow_inf_nan=False,
        ge=0.01,
        le=1.0,
        description=(
            "Distance between the two sensors, m: 1 cm (two parts side by side) … 1 m (the longest board a slipper "
            "or a garment carries)."
        ),
    ),
]


# The serial number printed on the board: stripped, never blank (carewatch.names).
SerialNumber = Annotated[str, Field(max_length=64), names.required("the board's serial number")]
KeyLabel = Annotated[str, Field(max_length=200), names.optional("the label")]


class DeviceCreate(BaseModel):
    serial_number: SerialNumber
    radio_id: int = Field(strict=True, ge=0, lt=2**32)
    kind: BoardKind | None = Field(
        default=None,
        description=(
            "pair (the paper's two ±3 g accelerometers), single (one of them) or imu (the IMU slipper board: "
            "LSM6DSO accelerometer and gyroscope). Default: pair, or single when n_sensors is 1."
        ),
    )
    n_sensors: int | None = Field(
        default=None, strict=True, ge=1, le=2, description="Accelerometers (the paper's boards): 1 or 2."
    )
    separation_m: SeparationM | None = None
    sampling_hz: float | None = Field(
        default=None,
        strict=True,
        allow_inf_nan=False,
        ge=1.0,
        le=2000.0,
        description=(
            "Sample rate, Hz: 1 … 2000 (human movement needs ≥ 1 Hz to be seen at all; the 10-bit ADC of the "
            "board and its radio carry at most a few hundred). Default: the kind's (162 Hz; the IMU board 104 Hz)."
        ),
    )

    @model_validator(mode="after")
    def _kind_matches_sensors(self) -> DeviceCreate:
        kind, n_sensors = self.kind, self.n_sensors
        if (
            kind is not None
            and n_sensors is not None
            and (board_spec(kind).accelerometers != n_sensors or kind is BoardKind.IMU)
        ):
            raise ValueError(f"n_sensors {self.n_sensors} does not fit kind {self.kind}: leave n_sensors out")
        return self

    @property
    def spec(self) -> BoardSpec:
        if self.kind is not None:
            return board_spec(self.kind)
        return board_spec(BoardKind.SINGLE if self.n_sensors == 1 else BoardKind.PAIR)


class DeviceUpdate(BaseModel):
    separation_m: SeparationM | None = None


class AssignmentOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    device_id: int
    patient_id: int
    start_at: datetime
    end_at: datetime | None


class DeviceOut(BaseModel):
    id: int
    serial_number: str
    radio_id: int
    kind: BoardKind
    n_sensors: int
    mount: str = Field(description="Where the current calibration says the board is worn: foot or body.")
    heading_source: HeadingSource = Field(description="Where shapes come from on this board and mount.")
    measures: str = Field(description="What the board measures where it is worn, in plain words.")
    mount_warning: str | None = Field(
        default=None, description="The newest analysed window's doubt about the calibration's mount (last 24 h)."
    )
    separation_m: float | None
    sampling_hz: float
    created_at: datetime
    last_frame_at: datetime | None
    frames_stored: int
    frames_duplicate: int
    frames_rejected: int
    crc_errors: int
    gaps: int
    frames_missing: int
    assignment: AssignmentOut | None


class AssignmentCreate(BaseModel):
    patient_id: int = Field(ge=1, le=2**31 - 1)
    start_at: BoundedDatetime | None = Field(
        default=None,
        description=(
            "Default: now.  A start in the past re-queues the board's windows from then on (their results go to "
            "the patient who wore the board) and withdraws the alerts raised since for someone else."
        ),
    )


class Unassign(BaseModel):
    at: BoundedDatetime | None = Field(
        default=None,
        description=(
            "Default: now.  A time in the past re-queues the board's windows from then on and withdraws the "
            "alerts raised since."
        ),
    )


class GapOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    start_seq: int
    end_seq: int
    start_at: datetime
    end_at: datetime
    n_missing: int
    detected_at: datetime


class KeyCreate(BaseModel):
    label: KeyLabel = ""


class KeyOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    key_id: str
    device_id: int | None
    label: str
    created_at: datetime
    revoked_at: datetime | None


class KeyCreated(KeyOut):
    secret: str = Field(description="The key to configure in the gateway; shown only now.")
