"""The schema the store made on start-up before it had migrations (d1cf816 and earlier).

A data file from then has every table of this revision and no
``alembic_version``: each table and index here is made only when it is absent,
so such a file is adopted as it is (and one from a release older still gets the
tables it lacked, as the store's ``CREATE TABLE IF NOT EXISTS`` gave them).

Revision ID: 0001
Revises:
Create Date: 2026-12-17
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Frozen here, not imported from tables.py: this revision must not change when the head does.
_REAL: sa.types.TypeEngine[float] = sa.Double().with_variant(sa.REAL(), "sqlite")
_COUNTER: sa.types.TypeEngine[int] = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def _pk() -> sa.Column:
    # ``id TEXT PRIMARY KEY``: SQLite lets such a key be NULL, and so it was.
    return sa.Column("id", sa.Text, primary_key=True, nullable=True)


def _tables() -> list[tuple[str, list, list[tuple[str, list[str]]]]]:
    """``(table, columns, indexes)`` in the order the store made them."""
    return [
        (
            "maps",
            [
                _pk(),
                sa.Column("name", sa.Text, nullable=False),
                sa.Column("kind", sa.Text, nullable=False),
                sa.Column("created", _REAL, nullable=False),
                sa.Column("summary", sa.Text, nullable=False),
                sa.Column("files", sa.Text, nullable=False),
            ],
            [],
        ),
        (
            "trains",
            [
                _pk(),
                sa.Column("name", sa.Text, nullable=False),
                sa.Column("created", _REAL, nullable=False),
                sa.Column("spec", sa.Text, nullable=False),
            ],
            [],
        ),
        (
            "plans",
            [
                _pk(),
                sa.Column("created", _REAL, nullable=False),
                sa.Column("status", sa.Text, nullable=False),
                sa.Column("doc", sa.Text, nullable=False),
            ],
            [("plans_created", ["created"])],
        ),
        (
            "idempotency",
            [
                sa.Column("key", sa.Text, primary_key=True, nullable=False),
                sa.Column("route", sa.Text, primary_key=True, nullable=False),
                sa.Column("body_hash", sa.Text, nullable=False),
                sa.Column("created", _REAL, nullable=False),
                sa.Column("status", sa.Integer, nullable=True),
                sa.Column("answer", sa.Text, nullable=True),
            ],
            [],
        ),
        (
            "vehicle_headers",
            [
                sa.Column("vehicle", sa.Text, primary_key=True, nullable=True),
                sa.Column("header_id", _COUNTER, nullable=False),
            ],
            [],
        ),
        (
            "orders",
            [
                _pk(),
                sa.Column("vehicle", sa.Text, nullable=False),
                sa.Column("plan_id", sa.Text, nullable=False),
                sa.Column("created", _REAL, nullable=False),
                sa.Column("status", sa.Text, nullable=False),
                sa.Column("doc", sa.Text, nullable=False),
            ],
            [("orders_by_vehicle", ["vehicle", "created"])],
        ),
        (
            "vehicles",
            [
                _pk(),
                sa.Column("updated", _REAL, nullable=False),
                sa.Column("doc", sa.Text, nullable=False),
            ],
            [],
        ),
    ]


def upgrade() -> None:
    """Apply this revision."""
    inspector = sa.inspect(op.get_bind())
    existing = set(inspector.get_table_names())
    for name, columns, indexes in _tables():
        if name not in existing:
            op.create_table(name, *columns)
            have: set[str] = set()
        else:
            have = {str(i["name"]) for i in inspector.get_indexes(name)}
        for index, cols in indexes:
            if index not in have:
                op.create_index(index, name, cols)
