"""Durable background work, and pending Idempotency-Keys a replica can be found to own.

- ``work``: one row per job, batch, audit or matrix, with its request (enough
  to run it again), progress, result, owner and heartbeat (``updated``), so a
  restart answers interrupted work instead of a 404.
- ``idempotency.owner`` and ``.updated``: a key whose first request was cut off
  (the server killed) is released by its owner's restart or once stale, instead
  of answering 409 for the key's whole TTL. Existing rows get ``owner = ''`` and
  ``updated = created``.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

_REAL: sa.types.TypeEngine[float] = sa.Double().with_variant(sa.REAL(), "sqlite")


def upgrade() -> None:
    """Apply this revision."""
    op.create_table(
        "work",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("kind", sa.Text, nullable=False),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("owner", sa.Text, nullable=False),
        sa.Column("created", _REAL, nullable=False),
        sa.Column("updated", _REAL, nullable=False),
        sa.Column("finished", _REAL, nullable=True),
        sa.Column("request", sa.Text, nullable=False),
        sa.Column("progress", sa.Text, nullable=False),
        sa.Column("result", sa.Text, nullable=False),
        sa.Column("cancel_requested", sa.Boolean, nullable=False, server_default=sa.false()),
        sa.Column("reason", sa.Text, nullable=True),
    )
    op.create_index("work_by_kind", "work", ["kind", "created"])
    op.create_index("work_by_status", "work", ["status", "owner"])
    # ADD COLUMN, not a batch copy of the table: instant on SQLite and PostgreSQL alike.
    op.add_column("idempotency", sa.Column("owner", sa.Text, nullable=False, server_default=""))
    op.add_column("idempotency", sa.Column("updated", _REAL, nullable=True))
    op.execute("UPDATE idempotency SET updated = created")
