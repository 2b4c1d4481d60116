"""Alarm management: escalation of unacknowledged alerts and what a snooze silences.

``alerts.escalation_level`` counts the escalation steps taken (0 none, 1 all
staff, 2 admins) and ``escalated_at`` dates the last one; ``alert_snoozes.scope``
says whether a snooze silences the staff's alarms, the relatives'
notifications or both (snoozes before this silenced the relatives' ones).

Revision ID: 0011
Revises: 0010
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | Sequence[str] | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # plain ADD COLUMN: a batch rebuild of ``alerts`` would cascade-delete its audit trail on SQLite
    op.add_column("alerts", sa.Column("escalation_level", sa.Integer(), nullable=False, server_default="0"))
    op.add_column("alerts", sa.Column("escalated_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("alert_snoozes", sa.Column("scope", sa.String(length=16), nullable=False, server_default="relatives"))


def downgrade() -> None:
    op.drop_column("alert_snoozes", "scope")
    op.drop_column("alerts", "escalated_at")
    op.drop_column("alerts", "escalation_level")
