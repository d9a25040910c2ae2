"""A sweep as it stands: its trials (state, values, jobs, curves) and what pruning saved, read
from Optuna's storage and the run store. ``tune status``, ``tune best`` and ``report tune`` read it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from roboaux_lab.db import resolve_url
from roboaux_lab.db.engine import display_name
from roboaux_lab.studies.sweep import SweepSpec
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.executor import STOPPED
from roboaux_lab.tune.objective import Cell, job_score
from roboaux_lab.tune.storage import journal_path, optuna_storage
from roboaux_lab.tune.tuner import cells_of, trial_cells


@dataclass(frozen=True, slots=True)
class TrialRow:
    number: int
    label: str
    """The enqueued trial's label ("defaults"), else ""."""
    state: str
    """COMPLETE, PRUNED, FAIL, RUNNING or WAITING."""
    value: float | None
    params: Mapping[str, Any]
    cells: tuple[Cell, ...]
    intermediate: Mapping[int, float]
    reason: str | None
    """Why it failed or was pruned."""
    pruner: str | None = None
    """The pruner it ran under (``space.describe``; ``A then B`` when resumed under another); None
    for a trial asked before trials recorded it."""
    sampler: str | None = None
    """The sampler that asked it (None as for ``pruner``)."""
    pruned_by: str | None = None
    """The pruner that pruned it (None unless the pruner did)."""

    @property
    def jobs(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(c.job for c in self.cells))


@dataclass(frozen=True, slots=True)
class SweepResults:
    sweep: SweepSpec
    trials: tuple[TrialRow, ...]
    baseline: tuple[Cell, ...]
    baseline_scores: Mapping[str, float]
    """Per env, the no-aux baseline's seed-mean score (NaN until it has succeeded)."""
    job_epochs: Mapping[str, int]
    """Epochs stored per job of the sweep's store study."""
    job_states: Mapping[str, str]
    importances: Mapping[str, float]
    """Each searched key's share of the objective's variance (PED-ANOVA over the completed
    trials; empty with fewer than two, or when Optuna cannot estimate them)."""

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for t in self.trials:
            out[t.state] = out.get(t.state, 0) + 1
        return out

    @property
    def best(self) -> TrialRow | None:
        done = [t for t in self.trials if t.state == "COMPLETE" and t.value is not None]
        if not done:
            return None
        pick = max if self.sweep.direction == "maximize" else min
        return pick(done, key=lambda t: (t.value, -t.number))

    def epochs_saved(self) -> tuple[int, int]:
        """(job-epochs the stopped jobs did not train, job-epochs trained in all): what pruning saved."""
        full = sweep_epochs(self.sweep)  # every job of a sweep trains its budget's epochs
        saved = sum(full - n for j, n in self.job_epochs.items() if self.job_states.get(j) in STOPPED)
        return saved, sum(self.job_epochs.values())


def sweep_epochs(sweep: SweepSpec) -> int:
    from roboaux_lab.studies.expand import expand

    return expand(sweep.study([sweep.baseline]))[0].config.loop.epochs


def load_results(sweep: SweepSpec, url: str | None) -> SweepResults:
    """Read a sweep's trials and their jobs.

    Raises:
        TuneError: The sweep never ran beside this store.
    """
    import optuna

    url = resolve_url(url)
    missing = f"no sweep {sweep.store_name!r} beside {display_name(url)}: run `roboaux tune run {sweep.name}`"
    path = journal_path(url)
    if path is not None and not path.is_file():
        raise TuneError(missing)
    storage = optuna_storage(url)
    if sweep.store_name not in optuna.get_all_study_names(storage):
        raise TuneError(missing)
    study = optuna.load_study(study_name=sweep.store_name, storage=storage)
    trials = tuple(_row(t) for t in study.get_trials(deepcopy=False))
    baseline = tuple(cells_of(sweep.study([sweep.baseline])))
    epochs, states, curves = _store(sweep, url)
    scores: dict[str, list[float]] = {}
    for c in baseline:
        ok = states.get(c.job) == "succeeded"
        scores.setdefault(c.env, []).append(
            job_score(curves.get(c.job, {}), sweep.objective.last) if ok else math.nan
        )
    means = {env: float(sum(v) / len(v)) for env, v in scores.items()}
    return SweepResults(sweep, trials, baseline, means, epochs, states, _importances(study))


def _importances(study: Any) -> dict[str, float]:
    """PED-ANOVA (Optuna's, no scikit-learn needed, unlike fANOVA) over the completed trials."""
    import optuna

    done = [t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.COMPLETE]
    if len(done) < 2:
        return {}
    try:
        found = optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator()
        )
    except (ValueError, RuntimeError, ZeroDivisionError):
        return {}
    return {k: float(v) for k, v in found.items()}


def _row(t: Any) -> TrialRow:
    attrs = t.user_attrs
    return TrialRow(
        number=t.number,
        label=str(attrs.get("label", "")),
        state=t.state.name,
        value=t.value,
        params=dict(t.params),
        cells=tuple(trial_cells(attrs)),
        intermediate=dict(t.intermediate_values),
        reason=attrs.get("fail_reason") or attrs.get("pruned_reason"),
        pruner=attrs.get("pruner"),
        sampler=attrs.get("sampler"),
        pruned_by=attrs.get("pruned_by"),
    )


def _store(sweep: SweepSpec, url: str) -> tuple[dict[str, int], dict[str, str], dict[str, dict[int, float]]]:
    """Per job of the sweep's store study: epochs stored, latest state, objective curve."""
    from roboaux_lab.db import StoreError
    from roboaux_lab.db.frames import runs
    from roboaux_lab.tune.executor import read_curves

    try:
        df = runs(study=sweep.store_name, db=url)
    except StoreError:
        return {}, {}, {}
    df = df.drop_duplicates("job")
    epochs = {
        j: (0 if math.isnan(e) else int(e))  # epochs count from 1
        for j, e in zip(df["job"], df["last_epoch"].astype(float), strict=True)
    }
    states = dict(zip(df["job"], df["state"], strict=True))
    return epochs, states, read_curves(url, sweep.store_name, sweep.objective.key, list(epochs))
