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
    from roboaux_lab.runner.executors.batch import BatchRun
    from roboaux_lab.runner.executors.dask_run import DaskRun
    from roboaux_lab.runner.options import RunEvents, RunOptions
    from roboaux_lab.runner.run import RunResult
    from roboaux_lab.studies.spec import StudySpec

__all__ = ["BATCH", "EXECUTORS", "BatchOptions", "RemoteOptions", "open_remote", "run_remote"]


def open_remote(
    spec: StudySpec,
    url: str,
    options: RunOptions,
    remote: RemoteOptions,
    say: Callable[[str], None] = print,
) -> DaskRun | BatchRun:
    """A checked, connected run on ``remote.executor``'s workers (``dask``, ``slurm`` or ``pbs``):
    bad input is refused here, before anything is submitted; ``.run(events)`` runs the study."""
    if remote.executor in BATCH:
        from roboaux_lab.runner.executors.batch import BatchRun

        return BatchRun(spec, url, options, remote, say)
    from roboaux_lab.runner.executors.dask_run import DaskRun

    return DaskRun(spec, url, options, remote, say)


def run_remote(
    spec: StudySpec,
    url: str,
    options: RunOptions,
    remote: RemoteOptions,
    events: RunEvents | None = None,
    say: Callable[[str], None] = print,
) -> RunResult:
    """Run a study on ``remote.executor``'s workers until no job is left to run."""
    with open_remote(spec, url, options, remote, say) as run:
        return run.run(events)
