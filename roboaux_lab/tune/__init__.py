"""Sweeps: Optuna's ask-and-tell over the run store (issue 14).

A sweep file (:mod:`roboaux_lab.studies.sweep`) names a search; :class:`Tuner` asks Optuna for
trials, turns each into jobs (one per env and seed, deduplicated by config hash), hands them to an
:class:`Executor`, reports each stored epoch to the trial for pruning and tells Optuna the
objective from the store's curves. Optuna's storage lives beside the run store
(:mod:`roboaux_lab.tune.storage`). No torch here: executors that train live above this part.
"""

from __future__ import annotations

from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.executor import Executor, JobProgress, read_curves, store_progress
from roboaux_lab.tune.fake import FakeExecutor
from roboaux_lab.tune.objective import Cell
from roboaux_lab.tune.storage import dashboard_target, journal_path, optuna_storage
from roboaux_lab.tune.tuner import NoTuneEvents, TuneEvents, Tuner, open_study, trial_cells

__all__ = [
    "Cell",
    "Executor",
    "FakeExecutor",
    "JobProgress",
    "NoTuneEvents",
    "TuneError",
    "TuneEvents",
    "Tuner",
    "dashboard_target",
    "journal_path",
    "open_study",
    "optuna_storage",
    "read_curves",
    "store_progress",
    "trial_cells",
]
