"""The tuner's bad-input and bad-state errors: the CLI prints each as one line."""

from __future__ import annotations


class TuneError(Exception):
    """A sweep that cannot run or be read: a changed search, a storage beside an unknown database,
    a baseline that did not succeed, no finished trial to write."""
