"""Notification channels, owners, follow-ups, pause and quiet hours of webhook subscriptions.

``webhook_subscriptions`` gains ``channel`` (``webhook`` for every existing
row; ``apprise`` keeps the whole Apprise URL encrypted in ``secret_*`` and its
redacted form in ``url``), ``owner_id`` (the account whose access governs
delivery: the user named by ``created_by``, NULL for the operator's CLI and
demo subscriptions; one whose maker's account is gone is disabled, as its
deliveries had stopped already), ``follow_ups`` (existing subscriptions keep what they
were sent before, withdrawals and escalations; new ones choose), ``paused``,
and quiet hours ``quiet_start_hour`` / ``quiet_end_hour`` in ``timezone``.

Revision ID: 0012
Revises: 0011
"""

from collections.abc import Sequence
from datetime import UTC, datetime

import sqlalchemy as sa
from alembic import op

revision: str = "0012"
down_revision: str | Sequence[str] | None = "0011"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLE = "webhook_subscriptions"
OWNER_FK = "fk_webhook_subscriptions_owner_id_users"
OPERATOR_CREATORS = ("", "cli", "demo")  # made by the site's operator, owned by no account (as in 0011's code)


def upgrade() -> None:
    # plain ADD COLUMN: a batch rebuild would cascade-delete the deliveries and attempts on SQLite
    op.add_column(TABLE, sa.Column("channel", sa.String(length=16), nullable=False, server_default="webhook"))
    if op.get_bind().dialect.name == "sqlite":  # SQLite takes a foreign key only inline in ADD COLUMN
        op.execute(
            f"ALTER TABLE {TABLE} ADD COLUMN owner_id INTEGER"
            f" CONSTRAINT {OWNER_FK} REFERENCES users (id) ON DELETE CASCADE"
        )
    else:
        op.add_column(
            TABLE,
            sa.Column(
                "owner_id",
                sa.Integer(),
                sa.ForeignKey("users.id", name=OWNER_FK, ondelete="CASCADE"),
                nullable=True,
            ),
        )
    op.add_column(
        TABLE, sa.Column("follow_ups", sa.JSON(), nullable=False, server_default='["withdrawn", "escalated"]')
    )
    op.add_column(TABLE, sa.Column("paused", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.add_column(TABLE, sa.Column("quiet_start_hour", sa.Integer(), nullable=True))
    op.add_column(TABLE, sa.Column("quiet_end_hour", sa.Integer(), nullable=True))
    op.add_column(TABLE, sa.Column("timezone", sa.String(length=64), nullable=False, server_default="UTC"))
    op.create_index("ix_webhook_subscriptions_owner_id", TABLE, ["owner_id"])
    subscriptions = sa.table(
        TABLE,
        sa.column("owner_id", sa.Integer),
        sa.column("created_by", sa.String),
        sa.column("disabled_at", sa.DateTime(timezone=True)),
        sa.column("disabled_reason", sa.String),
    )
    users = sa.table("users", sa.column("id", sa.Integer), sa.column("username", sa.String))
    owned = subscriptions.c.created_by.not_in(OPERATOR_CREATORS)
    conn = op.get_bind()
    conn.execute(
        sa.update(subscriptions)
        .where(owned)
        .values(owner_id=sa.select(users.c.id).where(users.c.username == subscriptions.c.created_by).scalar_subquery())
    )
    # their maker's account is gone: they were not delivered before, and must not become the operator's now
    conn.execute(
        sa.update(subscriptions)
        .where(owned, subscriptions.c.owner_id.is_(None), subscriptions.c.disabled_at.is_(None))
        .values(disabled_at=datetime.now(UTC), disabled_reason="access revoked: its owner's account no longer exists")
    )


def downgrade() -> None:
    op.drop_index("ix_webhook_subscriptions_owner_id", table_name=TABLE)
    for column in ("timezone", "quiet_end_hour", "quiet_start_hour", "paused", "follow_ups", "owner_id", "channel"):
        op.drop_column(TABLE, column)
