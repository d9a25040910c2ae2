"""Each trial records the sampler and pruner it ran under, since a resumed sweep may change them
(they are not in its identity): ``tune status`` names each rule with the trials it covers, a
pruned trial's reason names the rule that pruned it, and trials of an older tuner show "not
recorded"."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from tune_helpers import curve, sweep
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.tune import FakeExecutor, Tuner
from roboaux_lab.tune.space import describe

State = optuna.trial.TrialState
MEDIAN = {"name": "median", "n_startup_trials": 2, "n_warmup_steps": 1}
GOOD, BAD = (31.6, 20.0), (1.0, 1000.0)  # lambda near 10**1.5 learns fastest (tune_helpers.rate)
ENQUEUE = [{"label": f"lam {lam:g}", "params": {"aux.lam": lam}} for lam in (*GOOD, *BAD)]
BEST = "median compare=best n_startup_trials=2 n_warmup_steps=1 interval_steps=1 n_min_trials=1"
CURRENT = BEST.replace("compare=best", "compare=current")


def _status(folder: Path) -> list[str]:
    args = ["tune", "status", "s", "--studies-dir", str(folder), "--db", str(folder / "store.sqlite")]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "250"})  # wide: a rule's line is long
    assert result.exit_code == 0, result.output
    return [line.rstrip() for line in result.output.splitlines()]


def test_a_sweep_resumed_under_another_pruner_shows_both_rules_and_who_pruned(
    tmp_path: Path, url: str
) -> None:
    first = sweep(tmp_path, pruner=MEDIAN | {"compare": "best"}, enqueue=ENQUEUE)
    assert describe(first.pruner) == BEST  # the canonical line, every setting filled in
    Tuner(first, url, FakeExecutor(url, curve), parallel=1, trials=3).run()
    # the file's pruner changes (not the sweep's identity): the sweep resumes, under the new rule
    second = sweep(tmp_path, pruner=MEDIAN | {"compare": "current"}, enqueue=ENQUEUE)
    trials = Tuner(second, url, FakeExecutor(url, curve), parallel=1).run().get_trials()
    assert [t.state for t in trials] == [State.COMPLETE, State.COMPLETE, State.PRUNED, State.PRUNED]
    assert [t.user_attrs["pruner"] for t in trials] == [BEST] * 3 + [CURRENT]
    lines = _status(tmp_path)
    assert f"pruner: {BEST} (trials 0-2); {CURRENT} (trial 3)" in lines
    sampler = "tpe seed=3 multivariate=true constant_liar=true n_startup_trials=2 n_ei_candidates=24"
    assert f"sampler: {sampler} (trials 0-3)" in lines
    assert f"trial 2: pruned at epoch 2 by {BEST}" in lines
    assert f"trial 3: pruned at epoch 2 by {CURRENT}" in lines
    table = lines[: lines.index(f"pruner: {BEST} (trials 0-2); {CURRENT} (trial 3)")]
    assert table[1].split() == ["trial", "state", "value", "lam", "epochs"]  # the rules go under it


def test_trials_of_an_older_tuner_show_not_recorded(
    tmp_path: Path, url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = sweep(tmp_path)  # pruner "none"
    with monkeypatch.context() as m:  # a tuner from before trials recorded their rules
        m.setattr(Tuner, "_record_rules", lambda self, trial: None)
        Tuner(spec, url, FakeExecutor(url, curve), parallel=1, trials=2).run()
    Tuner(spec, url, FakeExecutor(url, curve), parallel=1).run()
    lines = _status(tmp_path)
    assert "pruner: none (trials 2-3); not recorded (trials 0-1)" in lines
    (sampler,) = [line for line in lines if line.startswith("sampler: ")]
    assert sampler.startswith("sampler: tpe seed=3 ") and sampler.endswith("; not recorded (trials 0-1)")


def test_a_trial_in_flight_when_the_pruner_changed_records_both(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=3)  # pruner "none"
    first = Tuner(spec, url, FakeExecutor(url, curve), parallel=3).run(max_polls=3)  # killed mid-sweep
    running = [t.number for t in first.get_trials() if t.state == State.RUNNING]
    assert running == [0, 1]  # the baseline holds the third slot
    again = sweep(tmp_path, trials=3, pruner=MEDIAN | {"compare": "current"})
    trials = Tuner(again, url, FakeExecutor(url, curve), parallel=3).run().get_trials()
    assert [t.user_attrs["pruner"] for t in trials] == [f"none then {CURRENT}"] * 2 + [CURRENT]
    assert f"pruner: none then {CURRENT} (trials 0-1); {CURRENT} (trial 2)" in _status(tmp_path)
