"""Rate limits: ``rate_hits``, one row per PDF report or test delivery a limit admitted, per user and per
patient (``report_pdf:user:17``), kept for the limit's window.

Revision ID: 0016
Revises: 0015
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0016"
down_revision: str | Sequence[str] | None = "0015"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "rate_hits",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("bucket", sa.String(length=64), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_rate_hits")),
    )
    op.create_index("ix_rate_hits_bucket_at", "rate_hits", ["bucket", "at"])


def downgrade() -> None:
    op.drop_index("ix_rate_hits_bucket_at", "rate_hits")
    op.drop_table("rate_hits")
