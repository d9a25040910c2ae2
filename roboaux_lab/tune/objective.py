"""A trial's score from its jobs' curves: per-epoch values (for pruning) and the final objective.

A job's score is the mean of its last ``objective.last`` stored values of ``objective.key`` (the
final epoch by default). Normalised (several envs, by default), each env's scores become
``(score - B) / |B|``, B the seed mean of the no-aux baseline's scores on that env: 0 is no aux,
+0.1 is 10 % better whatever the sign of B. ``mean`` averages envs of seed means; ``iqm`` is the
interquartile mean over every (env, seed) score (rliable's IQM: 25 % trimmed from each end).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from roboaux_lab.studies.sweep_search import Objective
from roboaux_lab.tune.errors import TuneError

Curve = Mapping[int, float]
"""One job's values of the objective key by epoch."""


@dataclass(frozen=True, slots=True)
class Cell:
    """One job of a trial."""

    env: str
    seed: int
    job: str
    """The config hash."""


def job_score(curve: Curve, last: int) -> float:
    """The mean of the last ``last`` stored values (NaN when there are none)."""
    epochs = sorted(curve)[-last:]
    return float(np.mean([curve[e] for e in epochs])) if epochs else math.nan


def baseline_scores(cells: Sequence[Cell], curves: Mapping[str, Curve], last: int) -> dict[str, float]:
    """Per env, the seed mean of the baseline jobs' scores."""
    by_env: dict[str, list[float]] = {}
    for c in cells:
        by_env.setdefault(c.env, []).append(job_score(curves.get(c.job, {}), last))
    return {env: float(np.mean(v)) for env, v in by_env.items()}


def _normalised(env: str, value: float, baseline: Mapping[str, float] | None) -> float:
    if baseline is None:
        return value
    b = baseline[env]
    if not math.isfinite(b) or abs(b) < 1e-12:
        raise TuneError(
            f"the no-aux baseline scores {b} on {env}: no relative score; set objective.normalise = false"
        )
    return (value - b) / abs(b)


def combine(
    objective: Objective, scores: Sequence[tuple[str, float]], baseline: Mapping[str, float] | None
) -> float:
    """(env, score) pairs, one per job, to the trial's value (see the module docstring)."""
    values = [(env, _normalised(env, s, baseline)) for env, s in scores]
    if objective.aggregate == "iqm":
        return iqm([v for _, v in values])
    by_env: dict[str, list[float]] = {}
    for env, v in values:
        by_env.setdefault(env, []).append(v)
    return float(np.mean([np.mean(v) for v in by_env.values()]))


def iqm(values: Sequence[float]) -> float:
    """The 25 %-trimmed mean (scipy.stats.trim_mean, as rliable's aggregate_iqm)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(values, dtype=float), 0.25))


def trial_value(
    objective: Objective,
    cells: Sequence[Cell],
    curves: Mapping[str, Curve],
    baseline: Mapping[str, float] | None,
) -> float:
    """The objective of a trial whose jobs all finished."""
    scores = [(c.env, job_score(curves.get(c.job, {}), objective.last)) for c in cells]
    return combine(objective, scores, baseline)


def common_epochs(cells: Sequence[Cell], curves: Mapping[str, Curve]) -> list[int]:
    """The epochs every job of the trial has a finite value for, in order."""
    sets = [{e for e, v in curves.get(c.job, {}).items() if math.isfinite(v)} for c in cells]
    return sorted(set.intersection(*sets)) if sets else []


def intermediate(
    objective: Objective,
    cells: Sequence[Cell],
    curves: Mapping[str, Curve],
    baseline: Mapping[str, float] | None,
    epoch: int,
) -> float:
    """The trial's value at one epoch (every job's value there), as the pruner compares trials."""
    return combine(objective, [(c.env, curves[c.job][epoch]) for c in cells], baseline)
