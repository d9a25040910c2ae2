"""The bridge to the local pool: a trial's jobs run by the runner (run_study in its own process),
a stop request ending them ``cancelled`` at an epoch boundary through the store, and a small sweep
through ``roboaux tune run`` on real (tiny Pendulum) training."""

from __future__ import annotations

import time
from pathlib import Path

import optuna
import pytest
from study_helpers import TINY_BASE
from sweep_helpers import write_sweep
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.commands.tune_pool import PoolExecutor
from roboaux_lab.config import make_config
from roboaux_lab.db import RunStore
from roboaux_lab.db.frames import runs
from roboaux_lab.runner.options import RunOptions
from roboaux_lab.studies.sweep import load_sweep
from roboaux_lab.tune import optuna_storage, trial_cells
from roboaux_lab.tune.executor import PRUNED, cancel_jobs


def _sweep(folder: Path, epochs: int, **fields: object) -> Path:
    data = {
        "name": "p",
        "envs": ["Pendulum-v1"],
        "seeds": [0],
        "budget": "smoke",
        "trials": 2,
        "base": {**TINY_BASE, "aux.losses": ["caus"], "loop.epochs": epochs},
        "search": {"aux.lam": {"type": "float", "low": 1.0, "high": 100.0, "log": True}},
        "pruner": "none",
        "enqueue": [{"label": "defaults"}],
    } | fields
    return write_sweep(folder, data)


def test_cancel_jobs_ends_waiting_and_running_jobs_and_leaves_finished_ones(url: str) -> None:
    store = RunStore(url)
    cfgs = [make_config(budget="smoke", overrides={"seed": s, "env.id": "Pendulum-v1"}) for s in range(3)]
    waiting, running, done = store.add_jobs(cfgs, "s", ["a"] * 3)
    (r,) = store.claim_next("s", "w", 1, "h", 1, [running])
    (d,) = store.claim_next("s", "w", 1, "h", 1, [done])
    store.log_epoch(r.attempt_id, 1, {"x": 1.0})
    store.finish_attempt(d.attempt_id, "succeeded")
    cancel_jobs(store, "s", [waiting, running, done])
    assert [(a.state, a.error) for a in store.attempts(waiting)] == [("cancelled", PRUNED)]
    assert [(a.state, a.error) for a in store.attempts(running)] == [("cancelled", PRUNED)]
    assert store.last_epoch(r.attempt_id) == 1  # the stored epochs stay
    assert [a.state for a in store.attempts(done)] == ["succeeded"]


def test_the_pool_runs_a_trial_and_a_stop_ends_it_at_an_epoch_boundary(tmp_path: Path, url: str) -> None:
    spec = load_sweep(_sweep(tmp_path, epochs=200))
    pool = PoolExecutor(url, RunOptions(workers=1, runs_dir=tmp_path / "runner"))
    study = spec.study([spec.arm("trial 0", spec.enqueued[0].params)])
    try:
        (job,) = pool.submit(study)
        assert pool.submit(study) == [job]  # idempotent: one runner per submission
        deadline = time.monotonic() + 120
        while pool.progress([job])[job].epochs < 2 and time.monotonic() < deadline:
            pool.wait(0.2)
        assert pool.progress([job])[job].epochs >= 2, "the runner trained no epoch in 120 s"
        pool.request_stop([job])
        while pool.subs["trial 0"].process.is_alive() and time.monotonic() < deadline:  # type: ignore[union-attr]
            pool.wait(0.2)
        got = pool.progress([job])[job]
        assert (got.state, got.error, got.final) == ("cancelled", PRUNED, True)
        assert 2 <= got.epochs < 200
        store = RunStore(url)
        (attempt,) = store.attempts(job)
        assert store.last_epoch(attempt.id) == got.epochs  # nothing stored after the stop
        # and its runner, with nothing left to run, has exited
        assert not pool.subs["trial 0"].process.is_alive()  # type: ignore[union-attr]
    finally:
        pool.close()


@pytest.mark.slow
def test_a_small_sweep_on_the_local_pool(tmp_path: Path) -> None:
    _sweep(tmp_path, epochs=4, trials=3, seeds=[0, 1], pruner={"name": "median", "n_startup_trials": 1})
    db = tmp_path / "db" / "store.sqlite"
    args = ["tune", "run", "p", "--studies-dir", str(tmp_path), "--db", str(db), "--poll", "0.5"]
    result = CliRunner().invoke(app, [*args, "--runs-dir", str(tmp_path / "runner")], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    trials = optuna.load_study(study_name="p", storage=optuna_storage(str(db))).get_trials()
    assert len(trials) == 3 and {t.state.name for t in trials} <= {"COMPLETE", "PRUNED"}
    table = runs(study="p", db=str(db))
    for t in trials:
        states = set(table[table["job"].isin([c.job for c in trial_cells(t.user_attrs)])]["state"])
        # a pruned trial's jobs were stopped, unless they had already finished when it was pruned
        assert states == {"succeeded"} if t.state.name == "COMPLETE" else states <= {"cancelled", "succeeded"}
    assert set(table[table["arm"] == "no aux"]["state"]) == {"succeeded"}
