"""A percentile pruner that judges a trial by its value NOW, not its best so far.

Optuna's :class:`~optuna.pruners.MedianPruner` (a ``PercentilePruner``) compares a trial's BEST
intermediate value over every step so far with the percentile of the completed trials' values at
the current step. An RL return curve is noisy and may start with a spike: in the quick HalfCheetah
sweep every trial's first normalised value was +0.15..+0.49, above every completed trial's later
values, so no trial could ever be pruned (24 trials, none pruned, three ending below -0.6).
:class:`CurrentPercentilePruner` compares the trial's value at the current step instead
(``[pruner] compare = "current"``); everything else (startup trials, warm-up, interval, minimum
trials at the step) is Optuna's rule, so ``compare = "best"`` and ``"current"`` differ only there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
from optuna.pruners import BasePruner
from optuna.study import StudyDirection
from optuna.trial import TrialState

if TYPE_CHECKING:
    import optuna


def checks_at(step: int, reported: Iterable[int], n_warmup_steps: int, interval_steps: int) -> bool:
    """Whether ``step`` is the first reported step at or past its pruning step (warm-up + k *
    interval): Optuna's rule, so a check missed for want of a report happens at the next one."""
    due = (step - n_warmup_steps) // interval_steps * interval_steps + n_warmup_steps
    before = max((s for s in reported if s != step), default=-1)
    return before < due


class CurrentPercentilePruner(BasePruner):
    """Prune a trial whose value at the current step is below the ``percentile`` (50: the median)
    of the completed trials' values at that step (above it, when minimising). A NaN current value
    is pruned, as Optuna prunes a trial whose values are all NaN."""

    def __init__(
        self,
        percentile: float = 50.0,
        n_startup_trials: int = 5,
        n_warmup_steps: int = 0,
        interval_steps: int = 1,
        *,
        n_min_trials: int = 1,
    ) -> None:
        if not 0.0 <= percentile <= 100.0:
            raise ValueError(f"percentile must be in [0, 100], got {percentile}")
        if n_startup_trials < 0 or n_warmup_steps < 0 or interval_steps < 1 or n_min_trials < 1:
            raise ValueError(
                "need n_startup_trials >= 0, n_warmup_steps >= 0, interval_steps >= 1, n_min_trials >= 1"
            )
        self.percentile, self.n_startup_trials = percentile, n_startup_trials
        self.n_warmup_steps, self.interval_steps = n_warmup_steps, interval_steps
        self.n_min_trials = n_min_trials

    def prune(self, study: optuna.study.Study, trial: optuna.trial.FrozenTrial) -> bool:
        completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        step = trial.last_step
        if not completed or len(completed) < self.n_startup_trials or step is None:
            return False
        if step < self.n_warmup_steps:
            return False
        if not checks_at(step, trial.intermediate_values.keys(), self.n_warmup_steps, self.interval_steps):
            return False
        current = trial.intermediate_values[step]
        if math.isnan(current):
            return True
        others = np.array([t.intermediate_values[step] for t in completed if step in t.intermediate_values])
        if len(others) < self.n_min_trials or np.isnan(others).all():
            return False
        maximize = study.direction == StudyDirection.MAXIMIZE
        p = float(np.nanpercentile(others, 100.0 - self.percentile if maximize else self.percentile))
        return current < p if maximize else current > p
