"""The revisions, oldest first by their number (Alembic orders them by ``down_revision``)."""
