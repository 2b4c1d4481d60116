"""Partial index of unanalysed frame chunks by arrival, for the worker's incremental planner.

Revision ID: 0004
Revises: 0003
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_index(
        "ix_frame_chunks_unanalysed_received",
        "frame_chunks",
        ["received_at"],
        unique=False,
        postgresql_where=sa.text("analysed_at IS NULL"),
        sqlite_where=sa.text("analysed_at IS NULL"),
    )


def downgrade() -> None:
    op.drop_index(
        "ix_frame_chunks_unanalysed_received",
        table_name="frame_chunks",
        postgresql_where=sa.text("analysed_at IS NULL"),
        sqlite_where=sa.text("analysed_at IS NULL"),
    )
