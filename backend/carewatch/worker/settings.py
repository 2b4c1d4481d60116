"""Worker settings (``CAREWATCH_WORKER_*``), separate from the service settings."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class WorkerSettings(BaseSettings):
    """Windows, leases and loop timing; every field is ``CAREWATCH_WORKER_<NAME>``."""

    model_config = SettingsConfigDict(env_prefix="CAREWATCH_WORKER_", env_file=".env", extra="ignore")

    window_s: float = Field(default=600.0, gt=0, description="Window length on a UTC grid (divides 3600 s ideally).")
    context_s: float = Field(default=30.0, ge=0, description="Frames analysed on each side of a window.")
    ready_grace_s: float = Field(default=15.0, ge=0, description="Wait after window end + context for late frames.")
    reopen_delay_s: float = Field(default=5.0, ge=0, description="Wait after a late chunk before re-analysis.")
    batch_windows: int = Field(default=4, ge=1, description="Windows claimed, and their results written, together.")
    lease_s: float = Field(default=120.0, gt=0, description="A claimed window is re-offered after this.")
    poll_s: float = Field(default=0.5, gt=0, description="Idle sleep between loop passes.")
    plan_s: float = Field(default=1.0, gt=0, description="How often new chunks are turned into windows.")
    plan_overlap_s: float = Field(default=60.0, ge=0, description="Incremental plans re-read this much (late commits).")
    full_plan_s: float = Field(default=60.0, gt=0, description="How often the planner reads every unanalysed chunk.")
    fall_scan_s: float = Field(default=0.5, gt=0, description="How often the fast fall path looks at new frames.")
    fall_lookback_s: float = Field(default=300.0, ge=0, description="First fast scan of a board starts this far back.")
    offline_check_s: float = Field(default=60.0, gt=0, description="How often boards are checked for silence.")
    alarm_check_s: float = Field(
        default=5.0,
        gt=0,
        description="How often silent boards after a fall and unacknowledged alerts (escalation) are looked at.",
    )
    heartbeat_s: float = Field(default=10.0, gt=0, description="Heartbeat period.")
    min_segment_s: float = Field(default=10.0, gt=0, description="Gap-free stretches shorter than this are skipped.")
    max_bout_s: float = Field(
        default=1800.0,
        ge=0,
        description=(
            "A bout still going at a window's end is followed this long past the window (one bout, one path); "
            "0 cuts bouts at the window's context."
        ),
    )
    bout_step_s: float = Field(
        default=120.0, gt=0, description="Frames read at a time while following a bout past its window."
    )
    deliveries: bool = Field(default=True, description="Also send webhooks from this process.")
    metadata_cache_s: float = Field(
        default=30.0, ge=0, description="Boards, patients, calibrations, thresholds cached."
    )
    max_attempts: int = Field(default=5, ge=1, description="A window failing this often is marked failed.")
    retry_delay_s: float = Field(default=60.0, ge=0, description="Wait before retrying a window that raised.")
    purge_every_s: float = Field(
        default=86400.0, ge=0, description="Retention purge period (one worker per period; 0 = never)."
    )
    purge_batch: int = Field(default=5000, ge=1, description="Chunks deleted per purge transaction.")
    analysis_delay_s: float = Field(default=0.0, ge=0, description="Fault injection for tests: sleep mid-window.")
