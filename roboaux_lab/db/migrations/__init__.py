"""Alembic migrations of the run store, run programmatically by :func:`roboaux_lab.db.init_db`."""
