"""The tuner's local workers: `roboaux worker` loops on the sweep's store study take trials' jobs
as they are stored, a stop request in the store ends a job ``pruned`` at an epoch boundary (kept,
resumable once cleared), and small sweeps through ``roboaux tune run`` on real (tiny Pendulum)
training, one of them killed and run again."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from study_helpers import TINY_BASE
from sweep_helpers import write_sweep
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.commands.tune_pool import WorkersExecutor
from roboaux_lab.config import make_config
from roboaux_lab.db import RunStore, StoreError
from roboaux_lab.db.frames import curves, runs
from roboaux_lab.runner.options import WorkerOptions
from roboaux_lab.studies.sweep import load_sweep
from roboaux_lab.tune import optuna_storage, trial_cells
from roboaux_lab.tune.executor import store_progress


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


def _until(what, deadline: float, ex: WorkersExecutor) -> None:  # type: ignore[no-untyped-def]
    while not what() and time.monotonic() < deadline:
        ex.wait(0.2)
    assert what(), f"not reached in time; the worker's log:\n{ex.log(0).read_text()[-2000:]}"


def test_a_stop_request_held_before_a_job_runs_makes_it_final_until_cleared(url: str) -> None:
    store = RunStore(url)
    (job,) = store.add_jobs([make_config(budget="smoke", overrides={"env.id": "Pendulum-v1"})], "s", ["a"])
    assert not store_progress(store, [job], 2)[job].final
    store.request_stop([job])
    got = store_progress(store, [job], 2)[job]
    assert (got.state, got.final, got.stopped) == ("pending", True, True)  # never claimed: done waiting
    store.clear_stop([job])
    assert not store_progress(store, [job], 2)[job].final


@pytest.mark.slow  # about 15 s of real training
def test_workers_prune_a_trial_at_an_epoch_boundary_and_take_new_jobs(tmp_path: Path, url: str) -> None:
    spec = load_sweep(_sweep(tmp_path, epochs=200))
    options = WorkerOptions(url=url, runs_dir=tmp_path / "runner", study=spec.store_name, poll_s=0.5)
    ex = WorkersExecutor(options, workers=1)
    store = RunStore(url)
    one = spec.study([spec.arm("trial 0", spec.enqueued[0].params)])
    try:
        (job,) = ex.submit(one)
        assert ex.submit(one) == [job] and len(ex.procs) == 1  # idempotent: one worker, one job
        deadline = time.monotonic() + 180
        _until(lambda: ex.progress([job])[job].epochs >= 2, deadline, ex)
        ex.request_stop([job])
        _until(lambda: ex.progress([job])[job].final, deadline, ex)
        got = ex.progress([job])[job]
        assert (got.state, got.stopped) == ("pruned", True) and 2 <= got.epochs < 200
        (attempt,) = store.attempts(job)
        assert store.last_epoch(attempt.id) == got.epochs  # stopped at a boundary, its epochs kept
        assert (tmp_path / "runner").exists() and ex.procs[0].is_alive()  # type: ignore[union-attr]
        # the same worker, idle, takes the next trial's job as soon as it is stored
        two = spec.study([spec.arm("trial 1", {"aux.lam": 3.0})])
        (other,) = ex.submit(two)
        _until(lambda: ex.progress([other])[other].epochs >= 1, deadline, ex)
        ex.request_stop([other])
        # cleared, the pruned job is runnable again and resumes after its stored epochs
        store.clear_stop([job])

        def resumed() -> bool:
            later = store.attempts(job)[1:]
            return bool(later) and (store.last_epoch(later[0].id) or 0) > got.epochs

        _until(resumed, deadline, ex)
        again = store.attempts(job)[1]
        assert again.resumed_from_epoch == got.epochs  # from the checkpoint of its stop
        before = store.epoch_metrics(attempt.id)
        assert {e: m for e, m in store.epoch_metrics(again.id).items() if e <= got.epochs} == before
        assert ex.exits == 0
    finally:
        ex.close()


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
    held = RunStore(str(db)).stop_requests(list(table["job"]))
    for t in trials:
        mine = table[table["job"].isin([c.job for c in trial_cells(t.user_attrs)])]
        if t.state.name == "COMPLETE":
            assert set(mine["state"]) == {"succeeded"}
            continue
        # a pruned trial's jobs hold a stop request: pruned by their worker, or interrupted first
        # (a pack mate's stop came one epoch earlier), unless they had already succeeded
        for job, state in zip(mine["job"], mine["state"], strict=True):
            assert state == "succeeded" or (job in held and state in ("pruned", "interrupted", "pending"))
    assert set(table[table["arm"] == "no aux"]["state"]) == {"succeeded"}


@pytest.mark.slow
def test_a_killed_tuner_run_again_ends_with_n_trials_and_no_orphan(tmp_path: Path) -> None:
    _sweep(tmp_path, epochs=30, trials=3, seeds=[0, 1])
    db = tmp_path / "db" / "store.sqlite"
    args = ["tune", "run", "p", "--studies-dir", str(tmp_path), "--db", str(db), "--poll", "0.5"]
    args += ["--runs-dir", str(tmp_path / "runner")]
    tuner = subprocess.Popen([sys.executable, "-m", "roboaux_lab", *args], stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and not _trained(db, 3):
            time.sleep(0.5)
        assert _trained(db, 3), "no trial job stored 3 epochs in 240 s"
    finally:
        tuner.kill()  # SIGKILL: nothing told; its workers stop at their epoch boundary (pdeathsig)
        tuner.wait()
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    trials = optuna.load_study(study_name="p", storage=optuna_storage(str(db))).get_trials()
    assert len(trials) == 3 and {t.state.name for t in trials} == {"COMPLETE"}
    table = runs(study="p", db=str(db))
    trial_jobs = {c.job for t in trials for c in trial_cells(t.user_attrs)}
    assert set(table[table["arm"] != "no aux"]["job"]) == trial_jobs  # no orphan job
    store = RunStore(str(db))
    attempts = {j: store.attempts(j) for j in table["job"]}
    assert all(a[-1].state == "succeeded" for a in attempts.values())
    # the kill left attempts interrupted (or lost), and the new workers resumed them
    assert any(len(a) > 1 and a[0].state in ("interrupted", "lost") for a in attempts.values())
    # from their checkpoints: every job's curve has each epoch once, as an uninterrupted run's
    df = curves(study="p", keys=["rollout/return_history"], db=str(db))
    assert all(e == list(range(1, 31)) for e in df.groupby("job")["epoch"].apply(sorted))
    assert set(df["job"]) == set(table["job"])


def _trained(db: Path, epochs: int) -> bool:
    try:
        table = runs(study="p", db=str(db))
    except StoreError:  # not created yet
        return False
    return bool((table[table["arm"] != "no aux"]["last_epoch"].fillna(0) >= epochs).any())
