"""The median pruner's compare setting on synthetic curves: a trial whose first value spikes and
then stays below the completed trials' median is pruned under "current" (its value at this step)
and not under "best" (Optuna's best so far); n_warmup_steps and interval_steps each move the
epoch it is pruned at; a tuner resumed with the setting changed prunes by the new rule."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import optuna
import pytest
from sweep_helpers import good_sweep, write_sweep
from tune_helpers import EPOCHS, curve, sweep

from roboaux_lab.config import RunConfig
from roboaux_lab.studies.errors import StudyError
from roboaux_lab.studies.sweep import load_sweep
from roboaux_lab.tune import FakeExecutor, Tuner
from roboaux_lab.tune.pruners import CurrentPercentilePruner
from roboaux_lab.tune.space import make_pruner

State = optuna.trial.TrialState
GOOD, SPIKY = (31.6, 20.0), 1.0  # lambda near 10**1.5 learns fastest; 1.0 slowest (tune_helpers.rate)
SPIKE = 1000.0


def spiky(cfg: RunConfig, epoch: int) -> float:
    """tune_helpers.curve, but lambda SPIKY's first return (epoch 2) is a spike above every value."""
    return SPIKE if cfg.aux.lam == SPIKY and epoch == 2 else curve(cfg, epoch)


def _sweep(tmp_path: Path, name: str = "s", **pruner: Any) -> Any:
    enqueue = [{"label": f"lam {lam:g}", "params": {"aux.lam": lam}} for lam in (*GOOD, SPIKY)]
    median = {"name": "median", "n_startup_trials": 2, "n_warmup_steps": 2} | pruner
    (tmp_path / name).mkdir(exist_ok=True)
    return sweep(tmp_path / name, trials=3, pruner=median, enqueue=enqueue)


def _last(tmp_path: Path, url: str, **pruner: Any) -> optuna.trial.FrozenTrial:
    """The spiky trial, run after the two good ones (one at a time: judged against both)."""
    trials = Tuner(_sweep(tmp_path, **pruner), url, FakeExecutor(url, spiky), parallel=1).run().get_trials()
    assert [t.state for t in trials[:2]] == [State.COMPLETE, State.COMPLETE]
    return trials[2]


def test_current_prunes_the_spiky_trial_and_best_does_not(tmp_path: Path, url: str) -> None:
    t = _last(tmp_path, url, compare="current")
    assert t.state == State.PRUNED and t.user_attrs["pruned_reason"] == "pruned at epoch 3"
    assert t.intermediate_values[2] == SPIKE  # checked at the warm-up's end, alive


def test_best_keeps_the_spiky_trial_to_the_end(tmp_path: Path, url: str) -> None:
    t = _last(tmp_path, url, compare="best")
    assert t.state == State.COMPLETE and sorted(t.intermediate_values) == list(range(2, EPOCHS + 1))
    # though after its spike it stayed below both good trials at every step
    good = [
        g.intermediate_values for g in optuna.load_study(study_name="s", storage=_storage(url)).trials[:2]
    ]
    assert all(t.intermediate_values[e] < min(g[e] for g in good) for e in range(3, EPOCHS + 1))


def _storage(url: str) -> Any:
    from roboaux_lab.tune import optuna_storage

    return optuna_storage(url)


def test_the_warm_up_delays_the_first_check(tmp_path: Path, url: str) -> None:
    # the spike at epoch 2 is inside a warm-up of 4: no check there or at 3; pruned at 4
    t = _last(tmp_path, url, compare="current", n_warmup_steps=4)
    assert t.state == State.PRUNED and t.user_attrs["pruned_reason"] == "pruned at epoch 4"


def test_the_interval_skips_checks(tmp_path: Path, url: str) -> None:
    # checks at 2 (the spike: alive) and 2 + 3 = 5, not at 3 or 4
    t = _last(tmp_path, url, compare="current", interval_steps=3)
    assert t.state == State.PRUNED and t.user_attrs["pruned_reason"] == "pruned at epoch 5"


def test_a_resumed_tuner_prunes_by_the_changed_setting(tmp_path: Path, url: str) -> None:
    first = Tuner(_sweep(tmp_path, compare="best"), url, FakeExecutor(url, spiky), parallel=1)
    study = first.run(max_polls=23)  # killed while the spiky trial is past its spike, alive under best
    t = study.get_trials()[2]
    assert t.state == State.RUNNING and 3 in t.intermediate_values and EPOCHS not in t.intermediate_values
    # the same sweep with compare changed: the sweep's identity holds, the tuner resumes
    again = _sweep(tmp_path, name="s2", compare="current")
    assert again.store_name == "s"
    trials = Tuner(again, url, FakeExecutor(url, spiky), parallel=1).run().get_trials()
    assert len(trials) == 3 and trials[2].state == State.PRUNED
    assert trials[2].user_attrs["pruned_reason"] == f"pruned at epoch {max(t.intermediate_values) + 1}"


def _study(direction: str, curves: list[list[float]]) -> optuna.Study:
    study = optuna.create_study(direction=direction)
    for values in curves:
        iv = dict(enumerate(values))
        study.add_trial(optuna.trial.create_trial(value=values[-1], intermediate_values=iv))
    return study


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["maximize", "minimize"])
def test_the_pruner_alone_both_directions(sign: float) -> None:
    done = [[sign * v for v in (0.2, 0.5, 0.6)], [sign * v for v in (0.3, 0.4, 0.7)]]
    study = _study("maximize" if sign > 0 else "minimize", done)
    pruner = CurrentPercentilePruner(n_startup_trials=2)
    live = study.ask()
    verdicts = []
    for step, v in enumerate((0.9, 0.1, math.nan)):
        live.report(sign * v, step)
        verdicts.append(pruner.prune(study, study.get_trials(deepcopy=False)[-1]))
    # the spike is above the median; 0.1 below it, though the best so far (0.9) is not; NaN: pruned
    assert verdicts == [False, True, True]
    best = optuna.pruners.MedianPruner(n_startup_trials=2)
    assert not best.prune(study, _study_trial(study, sign, (0.9, 0.1)))


def _study_trial(study: optuna.Study, sign: float, values: tuple[float, ...]) -> optuna.trial.FrozenTrial:
    t = study.ask()
    for step, v in enumerate(values):
        t.report(sign * v, step)
    return study.get_trials(deepcopy=False)[-1]


def test_compare_defaults_to_current_and_picks_the_class(tmp_path: Path) -> None:
    spec = load_sweep(write_sweep(tmp_path, good_sweep(pruner="median")))
    assert spec.pruner.settings["compare"] == "current"
    assert isinstance(make_pruner(spec.pruner), CurrentPercentilePruner)
    best = load_sweep(write_sweep(tmp_path, good_sweep(pruner={"name": "median", "compare": "best"})))
    assert type(make_pruner(best.pruner)) is optuna.pruners.MedianPruner


@pytest.mark.parametrize("value", ["worst", 1, True])
def test_a_bad_compare_fails_in_one_line(tmp_path: Path, value: Any) -> None:
    path = write_sweep(tmp_path, good_sweep(pruner={"name": "median", "compare": value}))
    with pytest.raises(
        StudyError, match=r"x\.toml: pruner\.compare: unknown compare .*; valid: current, best$"
    ):
        load_sweep(path)


def _bench() -> Any:
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "bench" / "pruning.py"
    spec = importlib.util.spec_from_file_location("bench_pruning", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_the_bench_replay_judges_a_trial_only_against_those_completed_before_it() -> None:
    bench = _bench()
    good = [0.5, 0.6, 0.7, 0.8]
    bad = [0.9, 0.1, 0.1, 0.1]  # a spike, then below every good trial
    study = optuna.create_study(direction="maximize")
    for values in (bad, good, good, bad):  # epochs from 1, as the tuner reports them
        iv = {e: v for e, v in enumerate(values, start=1)}
        study.add_trial(optuna.trial.create_trial(value=values[-1], intermediate_values=iv))
    stored = study.get_trials()
    settings = load_settings({"n_startup_trials": 1, "n_warmup_steps": 2})
    pruners = {r.split(" (")[0]: p for r, p in bench.rules(settings).items()}
    current = bench.replay("s", optuna.study.StudyDirection.MAXIMIZE, stored, pruners["median current"])
    # the first bad trial had nothing completed before it: kept; the last is cut at the warm-up's end
    # (epoch 2), below the median of the three completed before it
    assert current == {3: 2}
    assert bench.replay("s", optuna.study.StudyDirection.MAXIMIZE, stored, pruners["median best"]) == {}
    o = bench.outcome("current", stored, current, True)
    assert (o.epochs, o.epochs_unpruned, o.best_survives) == (3 * 4 + 2, 4 * 4, True)


def load_settings(median: dict[str, Any]) -> Any:
    from roboaux_lab.studies.sweep_search import PRUNERS, Settings

    return Settings("median", dict(PRUNERS["median"]) | median)


def test_the_bench_as_run_replay_judges_an_epoch_against_the_trials_completed_by_then() -> None:
    import datetime as dt

    bench = _bench()
    t0 = dt.datetime(2026, 1, 1)

    def frozen(number: int, start: float, end: float, values: list[float]) -> optuna.trial.FrozenTrial:
        at = [t0 + dt.timedelta(seconds=s) for s in (start, end)]
        iv = {e: v for e, v in enumerate(values, start=1)}
        return optuna.trial.FrozenTrial(
            number, State.COMPLETE, values[-1], at[0], at[1], {}, {}, {}, {}, iv, number
        )

    # B runs beside A: its epochs 2 and 3 (at 60 and 85 s) come before A completes (100 s)
    trials = [frozen(0, 0, 100, [0.5, 0.6, 0.7, 0.8]), frozen(1, 10, 110, [0.9, 0.1, 0.1, 0.1])]
    settings = load_settings({"n_startup_trials": 1, "n_warmup_steps": 2})
    median = next(p for r, p in bench.rules(settings).items() if r.startswith("median current"))
    assert bench.replay("s", optuna.study.StudyDirection.MAXIMIZE, trials, median) == {1: 2}
    median = next(p for r, p in bench.rules(settings).items() if r.startswith("median current"))
    assert bench.replay_as_run("s", optuna.study.StudyDirection.MAXIMIZE, trials, median) == {1: 4}


@pytest.mark.parametrize(
    ("startup", "warmup", "interval", "n_min"), [(0, 0, 1, 1), (2, 3, 2, 1), (1, 1, 3, 3), (3, 5, 1, 2)]
)
def test_on_rising_curves_current_and_optunas_best_agree(
    startup: int, warmup: int, interval: int, n_min: int
) -> None:
    # a rising curve's best so far is its current value: every other rule (startup, warm-up,
    # interval with missing steps, n_min_trials) must then give Optuna's verdicts, step by step
    import numpy as np

    rng = np.random.default_rng(startup * 100 + warmup * 10 + interval)
    study = optuna.create_study(direction="maximize")
    ours = CurrentPercentilePruner(
        n_startup_trials=startup, n_warmup_steps=warmup, interval_steps=interval, n_min_trials=n_min
    )
    optunas = optuna.pruners.MedianPruner(startup, warmup, interval, n_min_trials=n_min)
    agreed = pruned = 0
    for _ in range(20):
        steps = sorted(rng.choice(30, size=int(rng.integers(5, 30)), replace=False).tolist())
        # rising at rates that cross: a trial below the median at one step may be above at the next
        values = np.cumsum(rng.uniform(0.0, 2.0, len(steps))) * rng.uniform(0.5, 1.5)
        live = study.ask()
        for step, v in zip(steps, values, strict=True):
            live.report(float(v), step)
            frozen = study.get_trials(deepcopy=False)[-1]
            verdict = ours.prune(study, frozen)
            assert verdict == optunas.prune(study, frozen), (steps, step)
            agreed, pruned = agreed + 1, pruned + verdict
            if verdict:
                break
        study.tell(live, state=State.PRUNED) if verdict else study.tell(live, float(values[-1]))
    assert pruned > 0 and agreed > pruned  # the rules were exercised both ways
