"""The store's tables as SQLAlchemy Core sees them: the schema at the newest migration (head).

The migrations in ``migrations/versions`` make this schema; they keep their own
description of each step, so that an old revision never changes when this one
does. ``tests/service/test_storage.py`` checks that the two agree.
"""

from __future__ import annotations

import sqlalchemy as sa

__all__ = [
    "METADATA",
    "Real",
    "idempotency",
    "maps",
    "orders",
    "plans",
    "trains",
    "vehicle_headers",
    "vehicles",
    "work",
]

# Times are seconds since the epoch. SQLite's REAL is a double; PostgreSQL's REAL is a float4
# (a 2026 epoch to ~2 minutes), so there it is DOUBLE PRECISION.
Real: sa.types.TypeEngine[float] = sa.Double().with_variant(sa.REAL(), "sqlite")
# VDA 5050 header ids are uint32: past a PostgreSQL INTEGER's range. SQLite's INTEGER is 64-bit.
Counter: sa.types.TypeEngine[int] = sa.BigInteger().with_variant(sa.Integer(), "sqlite")

METADATA = sa.MetaData()

# Primary keys are nullable=True only so that SQLite's schema is the one the store made before
# migrations (``id TEXT PRIMARY KEY``, which SQLite lets be NULL); every write gives an id.
maps = sa.Table(
    "maps",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True, nullable=True),
    sa.Column("name", sa.Text, nullable=False),
    sa.Column("kind", sa.Text, nullable=False),
    sa.Column("created", Real, nullable=False),
    sa.Column("summary", sa.Text, nullable=False),
    sa.Column("files", sa.Text, nullable=False),
)
trains = sa.Table(
    "trains",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True, nullable=True),
    sa.Column("name", sa.Text, nullable=False),
    sa.Column("created", Real, nullable=False),
    sa.Column("spec", sa.Text, nullable=False),
)
plans = sa.Table(
    "plans",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True, nullable=True),
    sa.Column("created", Real, nullable=False),
    sa.Column("status", sa.Text, nullable=False),
    sa.Column("doc", sa.Text, nullable=False),
    sa.Index("plans_created", "created"),
)
idempotency = sa.Table(
    "idempotency",
    METADATA,
    sa.Column("key", sa.Text, primary_key=True, nullable=False),
    sa.Column("route", sa.Text, primary_key=True, nullable=False),
    sa.Column("body_hash", sa.Text, nullable=False),
    sa.Column("created", Real, nullable=False),
    sa.Column("status", sa.Integer, nullable=True),
    sa.Column("answer", sa.Text, nullable=True),
    # Revision 2: the replica answering a pending key, and when it last said it still was.
    sa.Column("owner", sa.Text, nullable=False, server_default=""),
    sa.Column("updated", Real, nullable=True),
)
vehicle_headers = sa.Table(
    "vehicle_headers",
    METADATA,
    sa.Column("vehicle", sa.Text, primary_key=True, nullable=True),
    sa.Column("header_id", Counter, nullable=False),
)
orders = sa.Table(
    "orders",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True, nullable=True),
    sa.Column("vehicle", sa.Text, nullable=False),
    sa.Column("plan_id", sa.Text, nullable=False),
    sa.Column("created", Real, nullable=False),
    sa.Column("status", sa.Text, nullable=False),
    sa.Column("doc", sa.Text, nullable=False),
    sa.Index("orders_by_vehicle", "vehicle", "created"),
)
vehicles = sa.Table(
    "vehicles",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True, nullable=True),
    sa.Column("updated", Real, nullable=False),
    sa.Column("doc", sa.Text, nullable=False),
)
# Revision 2: durable background work (jobs, batches, audits, matrices), one row each.
work = sa.Table(
    "work",
    METADATA,
    sa.Column("id", sa.Text, primary_key=True),
    sa.Column("kind", sa.Text, nullable=False),
    sa.Column("status", sa.Text, nullable=False),
    sa.Column("owner", sa.Text, nullable=False),
    sa.Column("created", Real, nullable=False),
    sa.Column("updated", Real, nullable=False),
    sa.Column("finished", Real, nullable=True),
    sa.Column("request", sa.Text, nullable=False),
    sa.Column("progress", sa.Text, nullable=False),
    sa.Column("result", sa.Text, nullable=False),
    sa.Column("cancel_requested", sa.Boolean, nullable=False, server_default=sa.false()),
    sa.Column("reason", sa.Text, nullable=True),
    sa.Index("work_by_kind", "kind", "created"),
    sa.Index("work_by_status", "status", "owner"),
)
