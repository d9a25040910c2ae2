"""Alembic environment: runs on the connection that init_db passes in, inside its transaction."""

from __future__ import annotations

from alembic import context

from roboaux_lab.db.models import Base

config = context.config

if context.is_offline_mode():  # `alembic upgrade --sql`: emit a script for a DBA to review
    context.configure(
        url=config.get_main_option("sqlalchemy.url"), target_metadata=Base.metadata, literal_binds=True
    )
    with context.begin_transaction():
        context.run_migrations()
else:
    connection = config.attributes["connection"]
    # render_as_batch: SQLite cannot ALTER most things; batch mode copies the table instead.
    context.configure(
        connection=connection, target_metadata=Base.metadata, render_as_batch=True, transactional_ddl=True
    )
    with context.begin_transaction():
        context.run_migrations()
