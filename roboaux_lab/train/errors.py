"""The trainer's bad-input error (checkpoint.py has its own for unreadable files)."""

from __future__ import annotations


class PackError(ValueError):
    """Members that cannot share a pack (they differ in a field the shared main step reads: pack_key)."""
