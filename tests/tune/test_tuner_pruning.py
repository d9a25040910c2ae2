"""Pruning on synthetic curves: bad trials end PRUNED at an epoch boundary with their jobs told to
stop; a diverged job makes its trial FAIL with the reason."""

from __future__ import annotations

from pathlib import Path

import optuna
from tune_helpers import EPOCHS, curve, sweep

from roboaux_lab.db import RunStore
from roboaux_lab.tune import FakeExecutor, Tuner, trial_cells
from roboaux_lab.tune.fake import STOPPED

State = optuna.trial.TrialState
GOOD, BAD = (31.6, 20.0), (1.0, 1000.0)  # lambda near 10**1.5 learns fastest (tune_helpers.rate)
MEDIAN = {"name": "median", "n_startup_trials": 2, "n_warmup_steps": 1, "interval_steps": 1}


def _enqueue(*lams: float) -> list[dict[str, object]]:
    return [{"label": f"lam {lam:g}", "params": {"aux.lam": lam}} for lam in lams]


def test_bad_trials_are_pruned_and_their_jobs_stop_at_an_epoch_boundary(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=4, pruner=MEDIAN, enqueue=_enqueue(*GOOD, *BAD))
    fake = FakeExecutor(url, curve)
    trials = Tuner(spec, url, fake, parallel=1).run().get_trials()
    assert [t.state for t in trials] == [State.COMPLETE, State.COMPLETE, State.PRUNED, State.PRUNED]
    store = RunStore(url)
    for t in trials[2:]:
        # epoch 1 has no return yet (NaN, not reported); epoch 2 is past the warm-up: pruned there
        assert sorted(t.intermediate_values) == [2] and t.user_attrs["pruned_reason"] == "pruned at epoch 2"
        for c in trial_cells(t.user_attrs):
            (attempt,) = store.attempts(c.job)
            assert (attempt.state, attempt.error) == ("pruned", STOPPED)
            assert store.stop_requests([c.job]) == {c.job}  # never claimed again until cleared
            assert store.last_epoch(attempt.id) == 2 < EPOCHS  # stopped at the next boundary
    assert set(fake.stopped) == {c.job for t in trials[2:] for c in trial_cells(t.user_attrs)}
    for t in trials[:2]:
        assert sorted(t.intermediate_values) == list(range(2, EPOCHS + 1))
        assert all(store.attempts(c.job)[-1].state == "succeeded" for c in trial_cells(t.user_attrs))
    # pruning saved the epochs the pruned jobs did not train
    assert fake.epochs_trained == (2 + 2 * 2) * EPOCHS + 2 * 2 * 2

    # another sweep asking for a pruned configuration shares its stopped job: PRUNED, nothing trained
    other = sweep(tmp_path, name="s2", trials=1, enqueue=_enqueue(BAD[0]))
    later = FakeExecutor(url, curve)
    (t,) = Tuner(other, url, later).run().get_trials()
    assert (
        t.state == State.PRUNED and "was stopped (a pruned trial shared it)" in t.user_attrs["pruned_reason"]
    )
    assert later.epochs_trained == 0  # its baseline is the first sweep's too


def test_a_diverged_job_fails_its_trial_with_the_reason(tmp_path: Path, url: str) -> None:
    spec = sweep(tmp_path, trials=2, enqueue=_enqueue(GOOD[0], 800.0))

    def diverges(cfg, epoch):  # type: ignore[no-untyped-def]
        return cfg.aux.lam == 800.0 and cfg.seed == 1 and epoch == 3

    fake = FakeExecutor(url, curve, diverges=diverges)
    good, bad = Tuner(spec, url, fake).run().get_trials()
    assert good.state == State.COMPLETE and bad.state == State.FAIL
    seed0, seed1 = trial_cells(bad.user_attrs)
    assert bad.user_attrs["fail_reason"] == (
        f"job {seed1.job[:16]} (Pendulum-v1 seed 1) diverged: non-finite actor or critic loss in epoch 3"
    )
    store = RunStore(url)
    assert store.attempts(seed1.job)[-1].state == "diverged"
    assert fake.stopped == [seed0.job] and store.attempts(seed0.job)[-1].state == "pruned"
