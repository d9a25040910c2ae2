"""The one error type of the report generator: bad input, reported as one line."""

from __future__ import annotations


class ReportError(ValueError):
    """A bad report request: an unknown figure, band or metric key, or nothing to report.

    The message says what was wrong and what is valid (for a key: the keys the store holds).
    """
