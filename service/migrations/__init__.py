"""Alembic migrations of the store's schema; :class:`~trailerplan.service.storage.Store` runs them on open."""
