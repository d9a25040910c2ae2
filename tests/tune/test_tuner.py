"""The tuner with the fake executor on a real store: trials and their jobs stored, enqueued trials
first, identical suggestions sharing one job, the objective from the stored curves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import optuna
import pytest
from tune_helpers import EPOCHS, curve, final, sweep

from roboaux_lab.config import make_config
from roboaux_lab.db import RunStore
from roboaux_lab.db.frames import runs
from roboaux_lab.tune import FakeExecutor, TuneError, Tuner, journal_path, optuna_storage, trial_cells

COMPLETE = optuna.trial.TrialState.COMPLETE


def test_a_sweep_stores_its_trials_and_jobs_and_runs_the_enqueued_trials_first(
    tmp_path: Path, url: str
) -> None:
    spec = sweep(
        tmp_path, trials=5, enqueue=[{"label": "defaults"}, {"label": "wide", "params": {"aux.lam": 300.0}}]
    )
    fake = FakeExecutor(url, curve)
    study = Tuner(spec, url, fake, parallel=2).run()
    trials = study.get_trials()
    assert len(trials) == 5 and all(t.state == COMPLETE for t in trials)
    assert [t.user_attrs.get("label") for t in trials[:2]] == ["defaults", "wide"]
    assert trials[0].params == {"aux.lam": 10.0} and trials[1].params == {"aux.lam": 300.0}
    # each trial is one job per seed, stored in the sweep's study under its arm, and succeeded
    table = runs(study="s", db=url)
    for t in trials:
        cells = trial_cells(t.user_attrs)
        assert [(c.env, c.seed) for c in cells] == [("Pendulum-v1", 0), ("Pendulum-v1", 1)]
        rows = table[table["arm"] == f"trial {t.number}"]
        assert set(rows["job"]) == {c.job for c in cells} and set(rows["state"]) == {"succeeded"}
        assert list(rows["aux.lam"]) == [t.params["aux.lam"]] * 2
        # the value is the seed mean of the final stored return, from the store's curves
        arm = {**spec.base, **spec.overrides(t.params)}
        cfgs = [make_config(budget="smoke", overrides=arm | {"env.id": c.env, "seed": c.seed}) for c in cells]
        assert t.value == pytest.approx(np.mean([final(c) for c in cfgs]))
    # the no-aux baseline ran first, and the enqueued trials before any sampled one
    order = list(table.sort_values("attempt")["arm"].drop_duplicates())
    assert order[:3] == ["no aux", "trial 0", "trial 1"]
    assert set(table[table["arm"] == "no aux"]["aux.losses"]) == {()}
    # Optuna's journal sits beside the SQLite store, and the study is the sweep's store name
    assert journal_path(url) == Path(url.removeprefix("sqlite:///")).with_name("store.optuna.journal")
    assert (journal_path(url) or Path("missing")).is_file()
    assert optuna.load_study(study_name="s", storage=optuna_storage(url)).best_value == study.best_value
    assert json.loads(study.user_attrs["sweep"])["search"][0]["key"] == "aux.lam"


def test_identical_suggestions_share_one_job(tmp_path: Path, url: str) -> None:
    # two configs, four trials: at least two trials ask for a config already asked for
    spec = sweep(tmp_path, trials=4, search={"net.width": {"type": "categorical", "choices": [16, 32]}})
    fake = FakeExecutor(url, curve)
    study = Tuner(spec, url, fake, parallel=2).run()
    trials = study.get_trials()
    assert len(trials) == 4 and all(t.state == COMPLETE for t in trials)
    jobs = {c.job for t in trials for c in trial_cells(t.user_attrs)}
    widths = {t.params["net.width"] for t in trials}
    assert len(jobs) == 2 * len(widths)  # one job per (config, seed), however many trials asked
    same = [t for t in trials if t.params["net.width"] == trials[0].params["net.width"]]
    assert len(same) >= 2 or len(widths) == 1
    assert {c.job for c in trial_cells(same[0].user_attrs)} == {
        c.job for c in trial_cells(same[-1].user_attrs)
    }
    # every job trained once: the baseline's 2 and the distinct trial jobs, EPOCHS epochs each
    assert fake.epochs_trained == (len(jobs) + 2) * EPOCHS
    with RunStore(url) as store:
        assert all(len(store.attempts(j)) == 1 for j in jobs)
    assert len({t.value for t in same}) == 1


def test_a_changed_sweep_is_refused_and_a_finished_one_runs_nothing(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=2)
    Tuner(spec, url, FakeExecutor(url, curve)).run()
    again = FakeExecutor(url, curve)
    assert len(Tuner(spec, url, again).run().get_trials()) == 2 and again.epochs_trained == 0
    # more trials: only the new ones run
    more = FakeExecutor(url, curve)
    assert len(Tuner(spec, url, more, trials=3).run().get_trials()) == 3 and more.epochs_trained == 2 * EPOCHS
    changed = sweep(tmp_path, trials=2, search={"aux.lam": {"type": "float", "low": 2.0, "high": 50.0}})
    with pytest.raises(TuneError, match=r"s.toml: the sweep changed .* since 's' started beside"):
        Tuner(changed, url, FakeExecutor(url, curve)).run()
