"""Alembic's environment: run with the connection the store hands over, in one transaction.

The store calls ``alembic.command.upgrade`` with ``config.attributes["connection"]``
set (see ``Store._migrate``). Run from the ``alembic`` command line instead,
``sqlalchemy.url`` in the config names the database.
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import context


def _run(connection: sa.Connection) -> None:
    # SQLite's DDL is transactional too: one revision's tables come whole or not at all.
    context.configure(connection=connection, transactional_ddl=True)
    with context.begin_transaction():
        context.run_migrations()


def main() -> None:
    """Migrate the connection the store handed over, or the URL of the ``alembic`` command line."""
    config = context.config
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = sa.create_engine(config.get_main_option("sqlalchemy.url") or "", poolclass=sa.pool.NullPool)
    with engine.connect() as conn:
        _run(conn)
    engine.dispose()


# Alembic runs this file under a name of its own; imported as the package's module (the doctest
# walk over every module does), there is no migration context and nothing to run.
if __name__ != "trailerplan.service.migrations.env":
    main()
