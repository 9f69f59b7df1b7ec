"""Alembic's environment: run with the connection the store hands over, in one transaction.

The store calls ``alembic.command.upgrade`` with ``config.attributes["connection"]``
set (see ``Store._migrate``). Run from the ``alembic`` command line instead,
``sqlalchemy.url`` in the config names the database.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import context

config = context.config


def _run(connection: sa.Connection) -> None:
    # SQLite's DDL is transactional too: one revision's tables come whole or not at all.
    context.configure(connection=connection, transactional_ddl=True)
    with context.begin_transaction():
        context.run_migrations()


connection = config.attributes.get("connection")
if connection is not None:
    _run(connection)
else:
    engine = sa.create_engine(config.get_main_option("sqlalchemy.url") or "", poolclass=sa.pool.NullPool)
    with engine.connect() as conn:
        _run(conn)
    engine.dispose()
