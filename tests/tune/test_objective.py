"""The objective: a job's final score, envs normalised by the no-aux baseline, mean or IQM; and a
sweep over two envs valued from the store as the formula says."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import optuna
import pytest
from scipy.stats import trim_mean
from tune_helpers import curve, final, sweep

from roboaux_lab.config import make_config
from roboaux_lab.studies.sweep_search import Objective
from roboaux_lab.tune import FakeExecutor, TuneError, Tuner
from roboaux_lab.tune.objective import Cell, combine, common_epochs, job_score

ENVS = ["Pendulum-v1", "MountainCarContinuous-v0"]


def test_a_jobs_score_is_the_mean_of_its_last_epochs() -> None:
    c = {0: math.nan, 1: 2.0, 2: 4.0, 3: 9.0}
    assert job_score(c, 1) == 9.0 and job_score(c, 2) == 6.5 and math.isnan(job_score({}, 1))
    cells = [Cell("a", 0, "j0"), Cell("a", 1, "j1")]
    assert common_epochs(cells, {"j0": c, "j1": {1: 1.0, 3: 2.0, 4: 3.0}}) == [1, 3]


def test_normalised_mean_and_iqm() -> None:
    scores = [("a", 12.0), ("a", 9.0), ("b", -50.0), ("b", -160.0)]
    base = {"a": 10.0, "b": -100.0}
    # relative to no aux: a 0.2, -0.1; b +0.5, -0.6 (better than a negative baseline is positive)
    assert combine(Objective(), scores, base) == pytest.approx(np.mean([0.05, -0.05]))
    rel = [0.2, -0.1, 0.5, -0.6]
    assert combine(Objective(aggregate="iqm"), scores, base) == pytest.approx(trim_mean(rel, 0.25))
    assert combine(Objective(), scores, None) == pytest.approx(np.mean([10.5, -105.0]))
    with pytest.raises(TuneError, match=r"the no-aux baseline scores 0\.0 on a: no relative score"):
        combine(Objective(), scores, {"a": 0.0, "b": 1.0})


@pytest.mark.parametrize("aggregate", ["mean", "iqm"])
def test_two_envs_are_valued_relative_to_the_baseline(tmp_path: Path, url: str, aggregate: str) -> None:
    spec = sweep(tmp_path, envs=ENVS, trials=2, objective={"aggregate": aggregate})
    assert spec.objective.normalise
    trials = Tuner(spec, url, FakeExecutor(url, curve)).run().get_trials()

    def cfg(env: str, seed: int, arm: dict[str, object]):  # type: ignore[no-untyped-def]
        o = {**spec.base, **arm, "env.id": env, "seed": seed}
        return make_config(profile="thesis", budget="smoke", overrides=o)

    base = {e: np.mean([final(cfg(e, s, dict(spec.objective.baseline))) for s in spec.seeds]) for e in ENVS}
    for t in trials:
        rel = {e: [(final(cfg(e, s, spec.overrides(t.params))) - base[e]) / abs(base[e]) for s in spec.seeds]
               for e in ENVS}  # fmt: skip
        want = (
            np.mean([np.mean(v) for v in rel.values()])
            if aggregate == "mean"
            else trim_mean([x for v in rel.values() for x in v], 0.25)
        )
        assert t.state == optuna.trial.TrialState.COMPLETE and t.value == pytest.approx(want)


def test_a_baseline_that_diverged_stops_a_normalised_sweep_in_one_line(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, envs=ENVS, trials=2)

    def diverges(cfg, epoch):  # type: ignore[no-untyped-def]
        return not cfg.aux.losses and cfg.env.id == ENVS[1] and epoch == 2

    with pytest.raises(TuneError, match=r"the no-aux baseline's job \w+ \(MountainCarContinuous-v0 seed 0\) "
                                        r"ended diverged: non-finite .* no trial has a value"):  # fmt: skip
        Tuner(spec, url, FakeExecutor(url, curve, diverges=diverges)).run()
