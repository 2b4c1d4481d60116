"""Usernames are unique without regard to case: ``users.username_folded``.

The folded name is the NFKC form of the username, case-folded
(``carewatch.accounts.models.fold_username``; repeated here so the
migration does not change when the code does), with a unique index; logins
and user creation look accounts up by it.

Existing accounts whose names collide once folded (``admin`` and ``ADMIN``)
cannot both keep them: the oldest (lowest id) keeps its name, each later one
is renamed to ``<name>-<id>`` (``ADMIN-7``, shortened to fit; a further
``-2``, ``-3`` … while that is taken), the webhook subscriptions it created
follow it, and every rename is logged as a warning
(``carewatch.migrations``) so the admin can tell the user their new login
name.  Nothing else changes (passwords, roles and sessions stay).

Revision ID: 0010
Revises: 0009
"""

import logging
import unicodedata
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | Sequence[str] | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

log = logging.getLogger("carewatch.migrations")
USERNAME_LENGTH = 64


def fold(name: str) -> str:
    return unicodedata.normalize("NFKC", name).casefold()


def _renamed(name: str, user_id: int, taken: set[str]) -> str:
    n = 1
    while True:
        suffix = f"-{user_id}" + (f"-{n}" if n > 1 else "")
        candidate = name[: USERNAME_LENGTH - len(suffix)] + suffix
        if fold(candidate) not in taken:
            return candidate
        n += 1


def upgrade() -> None:
    op.add_column("users", sa.Column("username_folded", sa.String(length=256), nullable=False, server_default=""))
    conn = op.get_bind()
    users = sa.table(
        "users", sa.column("id", sa.Integer), sa.column("username", sa.String), sa.column("username_folded", sa.String)
    )
    subscriptions = sa.table("webhook_subscriptions", sa.column("created_by", sa.String))
    rows = conn.execute(sa.select(users.c.id, users.c.username).order_by(users.c.id)).all()
    taken: set[str] = {fold(name) for _, name in rows}
    seen: set[str] = set()
    for user_id, name in rows:
        folded = fold(name)
        if folded in seen:
            new = _renamed(name, user_id, taken | seen)
            log.warning(
                "username %r (user %d) collides with an older account once case is ignored; "
                "renamed to %r: tell its user",
                name,
                user_id,
                new,
            )
            conn.execute(sa.update(users).where(users.c.id == user_id).values(username=new))
            conn.execute(sa.update(subscriptions).where(subscriptions.c.created_by == name).values(created_by=new))
            name, folded = new, fold(new)
            taken.add(folded)
        seen.add(folded)
        conn.execute(sa.update(users).where(users.c.id == user_id).values(username_folded=folded))
    op.create_index("uq_users_username_folded", "users", ["username_folded"], unique=True)


def downgrade() -> None:
    # plain DROP COLUMN (SQLite ≥ 3.35): a batch rebuild of ``users`` would cascade-delete its sessions
    op.drop_index("uq_users_username_folded", table_name="users")
    op.drop_column("users", "username_folded")
