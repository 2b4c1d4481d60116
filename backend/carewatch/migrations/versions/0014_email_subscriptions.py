"""E-mail subscriptions through the site's mail relay.

``webhook_subscriptions`` gains ``email`` (the address of a subscription of channel ``email``),
``confirmed_at`` (no alert goes to an address before its owner followed the link of the confirmation
e-mail) and ``confirmation_sent_at`` (when the newest confirmation e-mail was queued: older links are void).
Existing subscriptions are webhooks and Apprise channels: the columns stay empty for them.

Revision ID: 0014
Revises: 0013
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0014"
down_revision: str | Sequence[str] | None = "0013"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLE = "webhook_subscriptions"


def upgrade() -> None:
    # plain ADD COLUMN: a batch rebuild would cascade-delete the deliveries and attempts on SQLite
    op.add_column(TABLE, sa.Column("email", sa.String(length=254), nullable=True))
    op.add_column(TABLE, sa.Column("confirmed_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column(TABLE, sa.Column("confirmation_sent_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    for column in ("confirmation_sent_at", "confirmed_at", "email"):
        op.drop_column(TABLE, column)
