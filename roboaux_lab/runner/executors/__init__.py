"""Remote executors of ``study run``: engines that start ``roboaux worker`` processes elsewhere.

The store is the source of truth and workers pull from it; an executor only starts workers and
never owns job state. ``dask`` submits one long task per worker slot to a Dask scheduler
(:mod:`.dask_run`, :mod:`.task`); ``slurm`` and ``pbs`` start that scheduler's workers as batch
jobs through dask-jobqueue (:mod:`.batch`). The local pool (``--executor local``) stays in
:mod:`roboaux_lab.runner.pool`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from roboaux_lab.runner.executors.options import BATCH, EXECUTORS, BatchOptions, RemoteOptions

if TYPE_CHECKING:
    from roboaux_lab.runner.options import RunEvents, RunOptions
    from roboaux_lab.runner.run import RunResult
    from roboaux_lab.studies.spec import StudySpec

__all__ = ["BATCH", "EXECUTORS", "BatchOptions", "RemoteOptions", "run_remote"]


def run_remote(
    spec: StudySpec,
    url: str,
    options: RunOptions,
    remote: RemoteOptions,
    events: RunEvents | None = None,
    say: Callable[[str], None] = print,
) -> RunResult:
    """Run a study on ``remote.executor``'s workers (``dask``, ``slurm`` or ``pbs``) until it is done."""
    if remote.executor in BATCH:
        from roboaux_lab.runner.executors.batch import run_on_batch

        return run_on_batch(spec, url, options, remote, events, say)
    from roboaux_lab.runner.executors.dask_run import run_on_dask

    return run_on_dask(spec, url, options, remote, events, say)
