"""Board kinds and honest shapes.

``devices.kind`` names the board's kind (``pair``, ``single`` or ``imu``: ``carewatch.signal.boards``);
the boards stored before it get ``pair`` or ``single`` from their sensor count.  A bout now says where
its heading came from (``bouts.heading_source``: ``gyro``, ``pair`` or ``none``; null for bouts analysed
before heading sources were stated), and a bout of a board that cannot see heading has no ``path``,
``pattern`` or ``confidence``, so those columns accept null.  ``window_results.mount_warning`` says why a
window's signal does not look like its calibration's mount.

Revision ID: 0013
Revises: 0012
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | Sequence[str] | None = "0012"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

KINDS = "kind IN ('pair', 'single', 'imu')"


def upgrade() -> None:
    # plain ADD COLUMN: a batch rebuild of ``devices`` would cascade-delete its chunks and assignments on SQLite
    op.add_column("devices", sa.Column("kind", sa.String(length=16), nullable=False, server_default="pair"))
    op.execute("UPDATE devices SET kind = 'single' WHERE n_sensors = 1")
    if op.get_bind().dialect.name != "sqlite":  # SQLite cannot add a table constraint without a rebuild
        op.create_check_constraint(op.f("ck_devices_kind"), "devices", KINDS)
    op.add_column("window_results", sa.Column("mount_warning", sa.Text(), nullable=True))
    op.add_column("bouts", sa.Column("heading_source", sa.String(length=8), nullable=True))
    with op.batch_alter_table("bouts") as batch:  # nothing references bouts: a rebuild deletes nothing else
        batch.alter_column("pattern", existing_type=sa.String(length=16), nullable=True)
        batch.alter_column("confidence", existing_type=sa.Float(), nullable=True)
        batch.alter_column("path", existing_type=sa.JSON(), nullable=True)


def downgrade() -> None:
    op.execute("DELETE FROM bouts WHERE path IS NULL")
    with op.batch_alter_table("bouts") as batch:
        batch.alter_column("path", existing_type=sa.JSON(), nullable=False)
        batch.alter_column("confidence", existing_type=sa.Float(), nullable=False)
        batch.alter_column("pattern", existing_type=sa.String(length=16), nullable=False)
    op.drop_column("bouts", "heading_source")
    op.drop_column("window_results", "mount_warning")
    if op.get_bind().dialect.name != "sqlite":
        op.drop_constraint(op.f("ck_devices_kind"), "devices", type_="check")
    op.execute("DELETE FROM devices WHERE kind = 'imu'")
    op.drop_column("devices", "kind")
