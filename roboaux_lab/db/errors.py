"""Errors the store raises; each message names the database and what to do about it."""

from __future__ import annotations


class StoreError(Exception):
    """Base class of every error raised by :mod:`roboaux_lab.db`."""


class StoreNotFoundError(StoreError):
    """The database file does not exist (readers never create one)."""


class SchemaError(StoreError):
    """The database's schema is newer than this code, older than it (readers), or unversioned."""


class AttemptStateError(StoreError):
    """A write to an attempt that is no longer running (finished, or reaped as lost)."""


class NotADatabaseError(StoreError):
    """The store's path holds something that is not a SQLite database (left untouched)."""


class LeaseLostError(AttemptStateError):
    """A fenced write (attempt id and lease token) to an attempt this worker no longer holds: it
    was reaped (paused, partitioned, presumed dead) and the job may belong to another worker."""


class UnreachableError(StoreError):
    """The database server cannot be reached (or the URL names no database this code can use)."""
