"""Webhook signing secrets can be rotated with an overlap.

A rotation keeps the previous secret (encrypted like the current one) until
``previous_secret_expires_at``; until then every delivery carries both
signatures (Standard Webhooks allows several), so a receiver can switch at
its own pace.

Revision ID: 0009
Revises: 0008
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | Sequence[str] | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("webhook_subscriptions") as batch:
        batch.add_column(sa.Column("previous_secret_nonce", sa.LargeBinary(), nullable=True))
        batch.add_column(sa.Column("previous_secret_ciphertext", sa.LargeBinary(), nullable=True))
        batch.add_column(sa.Column("previous_secret_expires_at", sa.DateTime(timezone=True), nullable=True))
        batch.add_column(sa.Column("secret_rotated_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("webhook_subscriptions") as batch:
        batch.drop_column("secret_rotated_at")
        batch.drop_column("previous_secret_expires_at")
        batch.drop_column("previous_secret_ciphertext")
        batch.drop_column("previous_secret_nonce")
