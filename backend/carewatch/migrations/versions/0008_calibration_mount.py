"""Every stored calibration document says where its board is worn.

Calibration documents gained a ``mount`` field (``foot``: a slipper board, analysed stride by stride;
``body``: clothing, the rigid-board pipeline).  A document without it now means ``foot``, so the
documents stored before the field existed — all analysed by the body pipeline — are given
``mount: body`` here: upgrading never moves a board to the other pipeline by itself.

Revision ID: 0008
Revises: 0007
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | Sequence[str] | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

calibrations = sa.table("calibrations", sa.column("id", sa.Integer), sa.column("document", sa.JSON))


def upgrade() -> None:
    bind = op.get_bind()
    rows = bind.execute(sa.select(calibrations.c.id, calibrations.c.document)).all()
    for row in rows:
        if isinstance(row.document, dict) and "mount" not in row.document:
            bind.execute(
                calibrations.update()
                .where(calibrations.c.id == row.id)
                .values(document={**row.document, "mount": "body"})
            )


def downgrade() -> None:
    bind = op.get_bind()
    rows = bind.execute(sa.select(calibrations.c.id, calibrations.c.document)).all()
    for row in rows:
        if isinstance(row.document, dict) and "mount" in row.document:
            document = {key: value for key, value in row.document.items() if key != "mount"}
            bind.execute(calibrations.update().where(calibrations.c.id == row.id).values(document=document))
