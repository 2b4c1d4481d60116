"""Daily summaries keep their per-pattern seconds unrounded, so the worker can update a day
incrementally (new window results minus the replaced ones) instead of re-reading it.

Revision ID: 0005
Revises: 0004
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | Sequence[str] | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Null for existing rows: the worker recomputes such a day from its window results on first touch.
    with op.batch_alter_table("daily_summaries") as batch:
        batch.add_column(sa.Column("pattern_s", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("daily_summaries") as batch:
        batch.drop_column("pattern_s")
