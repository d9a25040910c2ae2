"""The runner: studies' jobs on a local pool of spawned worker processes that survives crashes,
or on long-lived workers anywhere that pull from one store.

:func:`run_study` is ``roboaux study run``, :func:`submit_study` ``roboaux study submit`` and
:func:`run_worker` ``roboaux worker``; see docs/studies.md for the guarantees (atomic claims,
dedupe by config hash, heartbeats and reaping, bounded retries, resume from checkpoints, packs).
"""

from __future__ import annotations

from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.jobs import JobView, job_views
from roboaux_lab.runner.memory import pack_sizes
from roboaux_lab.runner.options import RunEvents, RunOptions, WorkerOptions, WorkerResult
from roboaux_lab.runner.prune import prune_replay, prune_succeeded
from roboaux_lab.runner.remote import run_worker
from roboaux_lab.runner.run import RunResult, SubmitResult, prepare_study, run_study, submit_study

__all__ = [
    "JobView",
    "RunEvents",
    "RunOptions",
    "RunResult",
    "RunnerError",
    "SubmitResult",
    "WorkerOptions",
    "WorkerResult",
    "job_views",
    "pack_sizes",
    "prepare_study",
    "prune_replay",
    "prune_succeeded",
    "run_study",
    "run_worker",
    "submit_study",
]
