"""Packs across arms end to end (tiny Pendulum studies): ``study run`` forms them per ``--pack``; a
SIGKILL of a mixed pack's worker resumes every member from its checkpoint with each epoch stored
once; a member that diverges ends diverged while the others go on unchanged."""

from __future__ import annotations

import os
import signal
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch
from runner_helpers import assert_same_curve, cli_process, new_store, reference_curve, wait_for
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import RunStore, StoreError
from roboaux_lab.runner import pack as pack_mod
from roboaux_lab.runner import prepare_study
from roboaux_lab.runner.worker import WorkerTask, worker_main
from roboaux_lab.studies import JobSpec, expand, load_study
from roboaux_lab.train.loop import PackTrainer

ARMS = {"no aux": {"aux.losses": []}, "tc": {"aux.losses": ["tc"]}, "caus": {"aux.losses": ["caus"]}}
ENVS = ("Pendulum-v1", "MountainCarContinuous-v0")


def _study(tmp_path: Path, envs: tuple[str, ...] = ENVS, epochs: int = 2) -> tuple[Path, list[JobSpec]]:
    path = write_study(tmp_path, "mixed", arms=ARMS, seeds=(0, 1), envs=envs, epochs=epochs)
    return path, expand(load_study(path))


def _packs(store: RunStore, jobs: list[JobSpec]) -> list[list[JobSpec]]:
    """The jobs each worker process trained together (their first attempts share its pid)."""
    by_pid: dict[int | None, list[JobSpec]] = {}
    for j in jobs:
        by_pid.setdefault(store.attempts(j.hash)[0].pid, []).append(j)
    return sorted(by_pid.values(), key=lambda p: p[0].position)


@pytest.mark.parametrize(("pack", "envs", "sizes"), [("6", ENVS, [6, 6]), ("2", ENVS[:1], [2, 2, 2])])
def test_study_run_packs_the_arms_of_an_env_together(
    tmp_path: Path, pack: str, envs: tuple[str, ...], sizes: list[int]
) -> None:
    path, jobs = _study(tmp_path, envs)
    url = f"sqlite:///{tmp_path / 'store.sqlite'}"
    args = ["run", str(path), "--db", url, "--runs-dir", str(tmp_path / "runner"), "--pack", pack]
    result = CliRunner().invoke(study_app, args)
    assert result.exit_code == 0, result.output
    store = RunStore(url)
    packs = _packs(store, jobs)
    assert sorted(len(p) for p in packs) == sizes
    assert all(len({j.env for j in p}) == 1 for p in packs)
    if pack == "6":  # one pack per env holds all three arms, each member with its own curve
        assert all({j.arm for j in p} == set(ARMS) for p in packs)
        assert all(a.state == "succeeded" for j in jobs for a in store.attempts(j.hash))
        for j in jobs[1::2][:3]:  # seed 1 of each arm of the first env: the curve it gets alone
            assert_same_curve(store.epoch_metrics(store.attempts(j.hash)[0].id), reference_curve(j.config))
        log = (tmp_path / "runner" / jobs[0].hash[:16] / "log.txt").read_text()
        assert "pack of 6" in log
    store.close()


def _all_checkpointed(store: RunStore, jobs: list[JobSpec], epoch: int = 2) -> list[Any] | None:
    """Every job's running attempt, once each has a checkpoint at ``epoch`` or later."""
    try:
        out = []
        for j in jobs:
            atts = store.attempts(j.hash)
            if not atts or atts[-1].state != "running":
                return None
            arts = store.artifacts(atts[-1].id)
            if not any(a.kind == "checkpoint" and (a.epoch or 0) >= epoch for a in arts):
                return None
            out.append(atts[-1])
        return out
    except StoreError:  # the coordinator has not created the store yet
        return None


def test_a_killed_mixed_pack_resumes_every_member_with_each_epoch_stored_once(tmp_path: Path) -> None:
    epochs = 4
    path, jobs = _study(tmp_path, envs=("Pendulum-v1",), epochs=epochs)
    url, runs = f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "runner"
    args = ["run", str(path), "--db", url, "--runs-dir", str(runs), "--workers", "1"]
    proc = cli_process(args, tmp_path, start_new_session=True)
    store = RunStore(url)
    try:
        running = wait_for("every member's checkpoint", lambda: _all_checkpointed(store, jobs))
        assert len({a.pid for a in running}) == 1  # one pack of all 6: 3 arms x 2 seeds
        os.kill(running[0].pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    for j in jobs:
        first, second = store.attempts(j.hash)
        assert (first.state, second.state) == ("lost", "succeeded"), (first.error, second.error)
        killed_at = store.last_epoch(first.id)
        assert killed_at is not None and second.resumed_from_epoch is not None
        assert 2 <= second.resumed_from_epoch <= killed_at < epochs  # from its checkpoint
        # every epoch once, equal to an uninterrupted solo run's
        assert_same_curve(store.epoch_metrics(second.id), reference_curve(j.config))
        assert "resumes after epoch" in (runs / j.hash[:16] / "log.txt").read_text()
    assert len({store.attempts(j.hash)[1].pid for j in jobs}) == 1  # resumed as one pack
    store.close()


@pytest.mark.usefixtures("restore_process_state")
def test_a_diverged_member_of_a_mixed_pack_ends_diverged_and_the_others_go_on_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = new_store(tmp_path)
    path, _ = _study(tmp_path, envs=("Pendulum-v1",), epochs=3)
    jobs = prepare_study(store, load_study(path))
    poisoned = next(i for i, j in enumerate(jobs) if j.arm == "tc" and j.seed == 1)

    class Poisoned(PackTrainer):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            with torch.no_grad():  # the trainer's row of the caller's member ``poisoned``
                self.agent.nets.critic.head.flat[self.order.index(poisoned)] = float("nan")

    monkeypatch.setattr(pack_mod, "PackTrainer", Poisoned)
    runs = str(tmp_path / "runner")
    task = WorkerTask(0, "mixed", store.url, runs, 6, (), 2, 0.2, parent_pid=os.getppid())
    task = replace(task, redirect_output=False)
    worker_main(task, type("Q", (), {"put": lambda self, m: None})())
    for i, j in enumerate(jobs):
        (att,) = store.attempts(j.hash)
        if i == poisoned:
            assert att.state == "diverged" and "non-finite" in (att.error or "")
            assert sorted(store.epoch_metrics(att.id)) == [1]
        else:
            assert att.state == "succeeded", (j.label, att.error)
            assert_same_curve(store.epoch_metrics(att.id), reference_curve(j.config))
    store.close()
