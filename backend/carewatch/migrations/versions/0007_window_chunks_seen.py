"""Windows record how many chunks their analysis read, so the planner can tell that a chunk
committed after the analysis (though stamped before it) is new to a finished neighbour.

Revision ID: 0007
Revises: 0006
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | Sequence[str] | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("analysis_windows") as batch:
        batch.add_column(sa.Column("chunks_seen", sa.Integer(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("analysis_windows") as batch:
        batch.drop_column("chunks_seen")
