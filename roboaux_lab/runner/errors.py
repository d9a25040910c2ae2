"""The runner's error: the pool cannot do what it was asked."""

from __future__ import annotations


class RunnerError(RuntimeError):
    """Bad runner options, or worker processes that die before they can claim a job."""
