"""A killed tuner, started again on the same storage, re-attaches to its in-flight trials and
jobs: exactly N trials, none orphaned, every job's curve stored once per epoch."""

from __future__ import annotations

from pathlib import Path

import optuna
from tune_helpers import EPOCHS, curve, sweep

from roboaux_lab.db import RunStore
from roboaux_lab.db.frames import curves, runs
from roboaux_lab.tune import FakeExecutor, Tuner, optuna_storage, trial_cells
from roboaux_lab.tune.executor import FINAL

State = optuna.trial.TrialState


def test_a_killed_tuner_resumes_with_exactly_n_trials_and_no_orphan(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=6, enqueue=[{"label": "defaults"}])
    # the kill: the loop stops mid-sweep, nothing told or cleaned up, the fake's attempts left running
    first = Tuner(spec, url, FakeExecutor(url, curve), parallel=3).run(max_polls=3)  # 2 + the baseline
    in_flight = {t.number: t for t in first.get_trials() if t.state == State.RUNNING}
    assert len(in_flight) == 2 and all(t.user_attrs["jobs"] for t in in_flight.values())
    # and a trial asked just before the kill, its values drawn but its jobs never submitted
    study = optuna.load_study(study_name="s", storage=optuna_storage(url))
    orphan = study.ask()
    orphan.suggest_float("aux.lam", 1.0, 1000.0, log=True)
    assert "jobs" not in orphan.user_attrs

    fake = FakeExecutor(url, curve)
    trials = Tuner(spec, url, fake, parallel=2).run().get_trials()
    assert len(trials) == 6 and all(t.state == State.COMPLETE for t in trials)
    assert trials[orphan.number].params == orphan.params and trial_cells(trials[orphan.number].user_attrs)
    store = RunStore(url)
    for number, before in in_flight.items():
        # the same trial, the same jobs, resumed after their stored epochs (lost, then succeeded)
        assert trials[number].user_attrs["jobs"] == before.user_attrs["jobs"]
        for c in trial_cells(before.user_attrs):
            assert [a.state for a in store.attempts(c.job)] == ["lost", "succeeded"]
    # no orphan job: the store study holds exactly the trials' jobs and the baseline's
    table = runs(study="s", db=url)
    trial_jobs = {c.job for t in trials for c in trial_cells(t.user_attrs)}
    assert set(table[table["arm"] != "no aux"]["job"]) == trial_jobs
    assert set(table["state"]) <= set(FINAL)
    # every job's curve has each epoch once, as an uninterrupted run would store it
    df = curves(study="s", keys=["rollout/return_history"], db=url)
    per_job = df.groupby("job")["epoch"].apply(list)
    assert all(epochs == list(range(1, EPOCHS + 1)) for epochs in per_job)


def test_more_enqueued_trials_than_n_leave_the_rest_waiting(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=1, enqueue=[{"label": "a"}, {"label": "b", "params": {"aux.lam": 2.0}}])
    trials = Tuner(spec, url, FakeExecutor(url, curve)).run().get_trials()
    assert [t.state for t in trials] == [State.COMPLETE, State.WAITING]
    # run again with more trials: the waiting one runs next, and nothing is enqueued twice
    trials = Tuner(spec, url, FakeExecutor(url, curve), trials=2).run().get_trials()
    assert [(t.state, t.user_attrs["label"]) for t in trials] == [
        (State.COMPLETE, "a"),
        (State.COMPLETE, "b"),
    ]
