from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from carewatch.api.enums import NoteVisibility
from carewatch.behaviour.rules import KINDS
from carewatch.timebounds import BoundedDatetime

Kind = Literal[KINDS]  # type: ignore[valid-type]
Severity = Literal["info", "warning", "critical"]
Status = Literal["open", "acknowledged", "resolved"]


class AlertOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    kind: str
    severity: str
    audience: str
    status: str
    start_at: datetime
    end_at: datetime
    summary: str
    evidence: dict[str, Any]
    window_id: int | None
    notify: bool
    created_at: datetime
    updated_at: datetime
    acknowledged_by: str | None
    acknowledged_at: datetime | None
    acknowledge_note: str | None
    resolved_by: str | None
    resolved_at: datetime | None
    resolve_note: str | None


class Note(BaseModel):
    note: str | None = Field(default=None, max_length=2000)


class NoteText(BaseModel):
    text: str = Field(min_length=1, max_length=2000)
    visibility: NoteVisibility = Field(default=NoteVisibility.STAFF,
                                       description="staff (default) or relatives: who may read the note.")


class AuditOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    at: datetime
    actor: str
    action: str
    details: dict[str, Any]


class SnoozeIn(BaseModel):
    until: BoundedDatetime | None = None
    minutes: float | None = Field(default=None, gt=0, le=60 * 24 * 30)
    note: str | None = Field(default=None, max_length=2000)

    @model_validator(mode="after")
    def _one(self):
        if (self.until is None) == (self.minutes is None):
            raise ValueError("give exactly one of until or minutes")
        return self


class PatientSnoozeIn(SnoozeIn):
    kind: Kind


class SnoozeOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    patient_id: int
    kind: str
    until: datetime
    created_by: str
    created_at: datetime
    note: str | None
