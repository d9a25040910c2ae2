"""The tuner: one process, Optuna's ask-and-tell, every trial a set of jobs in the run store.

:class:`Tuner` keeps up to ``parallel`` trials in flight and refills as they end (no batches).
Each trial's values become one job per (env, seed) on the sweep's base (a one-arm study under
the sweep's store name, arm ``trial N``), so a configuration asked twice is one job (its hash).
After each stored epoch common to a trial's jobs it reports their value
(:func:`roboaux_lab.tune.objective.intermediate`) to the trial and asks the pruner; a pruned trial's
jobs are told to stop (those no other trial in flight shares). A diverged job, or one failed with
no retry left, makes its trial FAIL with the reason (user attr ``fail_reason``). The no-aux baseline
runs first; when the objective normalises, trials are valued once it has succeeded.

It is the Optuna study's only writer. Resume: the trial <-> jobs mapping is the trial's user attr
``jobs`` (``[env, seed, hash]`` each), written before the jobs are submitted; a tuner started
again on the same storage re-attaches to every RUNNING trial (one asked but not yet submitted gets
its values from the storage and is submitted now), so the sweep ends with exactly N trials and
none orphaned. The sweep's identity (envs, seeds, budget, profile, base, search, objective,
direction) is the study's user attr ``sweep``: a changed file is refused, not mixed in.

The sampler and pruner are not in that identity (a resumed sweep may change them), so each trial
records the rules it ran under (user attrs ``sampler`` and ``pruner``, :func:`describe`'s line; a
trial resumed under another pruner gets ``OLD then NEW``), and a trial the pruner prunes names the
rule in ``pruned_by``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from roboaux_lab.config import ConfigError
from roboaux_lab.db import resolve_url
from roboaux_lab.db.engine import display_name
from roboaux_lab.studies.expand import expand
from roboaux_lab.studies.spec import StudySpec
from roboaux_lab.studies.sweep import SweepSpec
from roboaux_lab.tune.errors import TuneError
from roboaux_lab.tune.executor import Executor, JobProgress, read_curves
from roboaux_lab.tune.objective import Cell, baseline_scores, common_epochs, intermediate, trial_value
from roboaux_lab.tune.space import describe, make_pruner, make_sampler, suggest
from roboaux_lab.tune.storage import optuna_storage

if TYPE_CHECKING:
    import optuna

NOT_RECORDED = "not recorded"
"""What a trial asked before trials recorded their rules ran under."""
THEN = " then "


class TuneEvents(Protocol):
    def trial_started(self, number: int, label: str, params: Mapping[str, Any], resumed: bool) -> None: ...
    def trial_ended(self, number: int, state: str, value: float | None, reason: str | None) -> None: ...


class NoTuneEvents:
    def trial_started(self, number: int, label: str, params: Mapping[str, Any], resumed: bool) -> None:
        pass

    def trial_ended(self, number: int, state: str, value: float | None, reason: str | None) -> None:
        pass


@dataclass
class _Flight:
    trial: optuna.Trial
    cells: list[Cell]
    reported: int = -1
    """The last epoch reported to the trial."""


def cells_of(study: StudySpec) -> list[Cell]:
    return [Cell(j.env, j.seed, j.hash) for j in expand(study)]


def open_study(sweep: SweepSpec, url: str, storage: Any = None) -> optuna.Study:
    """Create the sweep's Optuna study, or load it and check that the sweep did not change."""
    import optuna

    storage = storage or optuna_storage(url)
    study = optuna.create_study(
        storage=storage,
        study_name=sweep.store_name,
        direction=optuna.study.StudyDirection[sweep.direction.upper()],
        load_if_exists=True,
    )
    identity = sweep.identity_json()
    stored = study.user_attrs.get("sweep")
    if stored is None:
        study.set_user_attr("sweep", identity)
    elif stored != identity:
        raise TuneError(
            f"{sweep.source}: the sweep changed (envs, seeds, budget, profile, base, search, objective "
            f"or direction) since {sweep.store_name!r} started beside {display_name(resolve_url(url))}; "
            "its trials would not compare: give the sweep another name"
        )
    return study


class Tuner:
    def __init__(
        self,
        sweep: SweepSpec,
        url: str,
        executor: Executor,
        *,
        trials: int | None = None,
        parallel: int = 2,
        poll_s: float = 2.0,
        events: TuneEvents | None = None,
        storage: Any = None,
    ) -> None:
        if parallel < 1:
            raise TuneError(f"--workers must be at least 1, got {parallel}")
        self.sweep, self.url, self.executor = sweep, resolve_url(url), executor
        self.n = trials if trials is not None else sweep.trials
        if self.n < 1:
            raise TuneError(f"--trials must be at least 1, got {self.n}")
        self.parallel, self.poll_s = parallel, poll_s
        self.events = events or NoTuneEvents()
        self.storage = storage
        self.flights: dict[int, _Flight] = {}
        self.baseline: list[Cell] = []
        self.stopping: set[str] = set()
        """Jobs told to stop and not yet ended: the sweep ends once they have."""
        self.study: optuna.Study | None = None

    # --- the loop -----------------------------------------------------------------------------

    def run(self, max_polls: int | None = None) -> optuna.Study:
        """Run the sweep to N trials; returns the Optuna study. ``max_polls`` stops the loop after
        that many waits as a killed tuner stops (nothing told, nothing cleaned up): for tests."""
        import optuna

        study = open_study(self.sweep, self.url, self.storage)
        before = len(study.get_trials(deepcopy=False))
        study.sampler = make_sampler(self.sweep.sampler, before)
        study.pruner = make_pruner(self.sweep.pruner)
        self.study = study
        self._enqueue(study)
        self.baseline = self._submit(self.sweep.study([self.sweep.baseline]))
        for frozen in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
            # re-attach: Optuna's own way to a live Trial of a stored one (its ask does the same)
            reported = max(frozen.intermediate_values, default=-1)
            self._start(optuna.trial.Trial(study, frozen._trial_id), resumed=True, reported=reported)
        polls = 0
        while True:
            base_done, stopped = self._update(study)
            self._launch(study, base_done)
            if not self.flights and self._started(study) >= self.n and base_done and stopped:
                return study
            if max_polls is not None and polls >= max_polls:
                return study
            self.executor.wait(self.poll_s)
            polls += 1

    def _enqueue(self, study: optuna.Study) -> None:
        if study.user_attrs.get("enqueued"):
            return  # once per sweep: a resumed tuner does not queue its references again
        for e in self.sweep.enqueued:
            study.enqueue_trial(dict(e.params), user_attrs={"label": e.label}, skip_if_exists=True)
        study.set_user_attr("enqueued", True)

    def _started(self, study: optuna.Study) -> int:
        import optuna

        waiting = optuna.trial.TrialState.WAITING
        return sum(t.state != waiting for t in study.get_trials(deepcopy=False))

    def _launch(self, study: optuna.Study, base_done: bool) -> None:
        # the baseline holds one slot until it ends: it runs first, and trials can be valued after it
        while len(self.flights) + (not base_done) < self.parallel and self._started(study) < self.n:
            self._start(study.ask(), resumed=False)

    def _submit(self, spec: StudySpec) -> list[Cell]:
        cells = cells_of(spec)
        got = self.executor.submit(spec)
        if got != [c.job for c in cells]:  # pragma: no cover - an executor that breaks the contract
            raise TuneError(f"the executor returned jobs {got[:3]}... for {[c.job for c in cells][:3]}...")
        return cells

    def _start(self, trial: optuna.Trial, *, resumed: bool, reported: int = -1) -> None:
        import optuna

        self._record_rules(trial)
        params = suggest(trial, self.sweep)
        label = str(trial.user_attrs.get("label", ""))
        spec = self.sweep.study([self.sweep.arm(f"trial {trial.number}", params)])
        try:
            cells = cells_of(spec)
        except ConfigError as e:  # a combination of values the config refuses
            self._tell(trial, optuna.trial.TrialState.FAIL, reason=f"config: {e}")
            return
        trial.set_user_attr("jobs", [[c.env, c.seed, c.job] for c in cells])  # before submitting
        self._submit(spec)
        self.flights[trial.number] = _Flight(trial, cells, reported)
        self.events.trial_started(trial.number, label, params, resumed)

    def _record_rules(self, trial: optuna.Trial) -> None:
        """The sampler and pruner this trial runs under, before its jobs are submitted. One asked
        before (it has jobs) keeps its sampler (its values are drawn) and appends a changed pruner."""
        attrs = trial.user_attrs
        asked = "jobs" in attrs
        if "sampler" not in attrs and not asked:
            trial.set_user_attr("sampler", describe(self.sweep.sampler))
        rule, had = describe(self.sweep.pruner), attrs.get("pruner")
        if had is None:
            trial.set_user_attr("pruner", f"{NOT_RECORDED}{THEN}{rule}" if asked else rule)
        elif had.rsplit(THEN, 1)[-1] != rule:
            trial.set_user_attr("pruner", f"{had}{THEN}{rule}")

    # --- watching the trials in flight ----------------------------------------------------------

    def _update(self, study: optuna.Study) -> tuple[bool, bool]:
        """Report, prune and tell what the store now says; (whether the baseline has ended,
        whether every job told to stop has)."""
        jobs = [c.job for f in self.flights.values() for c in f.cells] + [c.job for c in self.baseline]
        progress = self.executor.progress([*jobs, *self.stopping])
        self.stopping = {j for j in self.stopping if not progress[j].final}
        curves = read_curves(self.url, self.sweep.store_name, self.sweep.objective.key, jobs)
        base_done, base = self._baseline(progress, curves)
        for number, flight in list(self.flights.items()):
            self._judge(number, flight, progress, curves, base_done, base)
        return base_done, not self.stopping

    def _baseline(
        self, progress: Mapping[str, JobProgress], curves: Mapping[str, Mapping[int, float]]
    ) -> tuple[bool, dict[str, float] | None]:
        """(whether the baseline ended, its per-env scores when the objective normalises by it)."""
        states = [progress[c.job] for c in self.baseline]
        bad = next(
            (c for c, p in zip(self.baseline, states, strict=True) if p.final and p.state != "succeeded"),
            None,
        )
        if bad is not None and self.sweep.objective.normalise:
            p = progress[bad.job]
            raise TuneError(
                f"the no-aux baseline's job {bad.job[:16]} ({bad.env} seed {bad.seed}) ended {p.state}"
                f"{': ' + p.error if p.error else ''}; the objective normalises by it: no trial has a value"
            )
        done = all(p.final for p in states)
        if not self.sweep.objective.normalise:
            return done, None
        return done, baseline_scores(self.baseline, curves, self.sweep.objective.last) if done else None

    def _judge(
        self,
        number: int,
        flight: _Flight,
        progress: Mapping[str, JobProgress],
        curves: Mapping[str, Mapping[int, float]],
        base_done: bool,
        base: Mapping[str, float] | None,
    ) -> None:
        import optuna

        state = optuna.trial.TrialState
        ps = [progress[c.job] for c in flight.cells]
        for c, p in zip(flight.cells, ps, strict=True):
            if p.state == "diverged" or (p.state == "failed" and p.final):
                why = f"job {c.job[:16]} ({c.env} seed {c.seed}) {p.state}: {p.error or 'no reason stored'}"
                self._stop(number, flight, progress)
                self._tell(flight.trial, state.FAIL, reason=why)
                return
        ready = not self.sweep.objective.normalise or base is not None
        if not ready:
            return
        objective = self.sweep.objective
        for epoch in (e for e in common_epochs(flight.cells, curves) if e > flight.reported):
            flight.trial.report(intermediate(objective, flight.cells, curves, base, epoch), epoch)
            flight.reported = epoch
            if flight.trial.should_prune():
                self._stop(number, flight, progress)
                flight.trial.set_user_attr("pruned_by", describe(self.sweep.pruner))
                self._tell(flight.trial, state.PRUNED, reason=f"pruned at epoch {epoch}")
                return
        stopped = [c for c, p in zip(flight.cells, ps, strict=True) if p.stopped]
        if stopped:
            why = f"job {stopped[0].job[:16]} ({stopped[0].env} seed {stopped[0].seed}) was stopped"
            self._stop(number, flight, progress)
            self._tell(flight.trial, state.PRUNED, reason=why + " (a pruned trial shared it)")
        elif all(p.state == "succeeded" for p in ps):
            value = trial_value(objective, flight.cells, curves, base)
            if math.isfinite(value):
                self._tell(flight.trial, state.COMPLETE, value=value)
            else:
                self._tell(flight.trial, state.FAIL, reason=f"the objective is {value}")

    def _stop(self, number: int, flight: _Flight, progress: Mapping[str, JobProgress]) -> None:
        """Ask the executor to stop the trial's unfinished jobs that nothing else in flight uses."""
        others = {c.job for n, f in self.flights.items() if n != number for c in f.cells}
        others |= {c.job for c in self.baseline}
        mine = [c.job for c in flight.cells if c.job not in others and not progress[c.job].final]
        if mine:
            self.executor.request_stop(list(dict.fromkeys(mine)))
            self.stopping.update(mine)

    def _tell(
        self, trial: optuna.Trial, state: Any, *, value: float | None = None, reason: str | None = None
    ) -> None:
        assert self.study is not None
        if reason is not None:
            trial.set_user_attr("fail_reason" if state.name == "FAIL" else "pruned_reason", reason)
        if value is not None:
            self.study.tell(trial, value)
        else:
            self.study.tell(trial, state=state)
        self.flights.pop(trial.number, None)
        self.events.trial_ended(trial.number, state.name, value, reason)


def trial_cells(attrs: Mapping[str, Any]) -> Sequence[Cell]:
    """A trial's jobs from its user attrs (empty before they were submitted)."""
    return [Cell(str(env), int(seed), str(job)) for env, seed, job in attrs.get("jobs", [])]
