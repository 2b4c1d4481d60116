"""Incidents: the alerts of one event in one thread.

``alerts.incident_id`` is the id of the first alert of the incident an alert belongs to (its own for the
first: every existing alert is an incident of its own).  Subscriptions get the follow-up ``updated`` (another
alert of an incident they were told of, such as no signal after the fall); the existing ones keep hearing
of such alerts, which reached them before as alerts of their own.

Revision ID: 0015
Revises: 0014
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0015"
down_revision: str | Sequence[str] | None = "0014"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # plain ADD COLUMN: a batch rebuild of ``alerts`` would cascade-delete its audit trail on SQLite
    op.add_column("alerts", sa.Column("incident_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite")))
    op.execute("UPDATE alerts SET incident_id = id")
    op.create_index("ix_alerts_incident_id", "alerts", ["incident_id"])
    subscriptions = sa.table("webhook_subscriptions", sa.column("id", sa.Integer), sa.column("follow_ups", sa.JSON))
    conn = op.get_bind()
    for sub_id, follow_ups in conn.execute(sa.select(subscriptions.c.id, subscriptions.c.follow_ups)).all():
        if "updated" not in (follow_ups or []):
            conn.execute(
                sa.update(subscriptions)
                .where(subscriptions.c.id == sub_id)
                .values(follow_ups=[*(follow_ups or []), "updated"])
            )


def downgrade() -> None:
    op.drop_index("ix_alerts_incident_id", "alerts")
    op.drop_column("alerts", "incident_id")
