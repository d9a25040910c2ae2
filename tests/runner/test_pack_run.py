"""A worker's whole life in this process (no spawn, fast): claim, train, record, resume, fail, diverge."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
import torch
from runner_helpers import assert_same_curve, new_store, reference_curve
from study_helpers import write_study

from roboaux_lab.db import RunStore
from roboaux_lab.runner import pack as pack_mod
from roboaux_lab.runner import prepare_study
from roboaux_lab.runner.worker import Claimed, Ended, Started, WorkerTask, worker_main
from roboaux_lab.studies import JobSpec, load_study
from roboaux_lab.train.loop import PackTrainer

pytestmark = pytest.mark.usefixtures("restore_process_state")  # worker_main runs in this process


class ListQueue:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def put(self, item: Any) -> None:
        self.items.append(item)

    def of(self, kind: type) -> list[Any]:
        return [m for m in self.items if isinstance(m, kind)]


def _setup(
    tmp_path: Path,
    seeds: tuple[int, ...] = (0, 1),
    epochs: int = 3,
    store_name: str = "store.sqlite",
    backprop: str = "manual",
) -> tuple[RunStore, list[JobSpec], Path]:
    store = new_store(tmp_path, store_name)
    arm = {"aux.losses": ["caus"], "ddpg.backprop": backprop}
    spec = load_study(write_study(tmp_path, "p", arms={"caus": arm}, seeds=seeds, epochs=epochs))
    return store, prepare_study(store, spec), tmp_path / "runner"


def _work(store: RunStore, runs: Path, pack_max: int = 2, prune: bool = False) -> ListQueue:
    q = ListQueue()
    task = WorkerTask(
        slot=0,
        study="p",
        url=store.url,
        runs_dir=str(runs),
        pack_max=pack_max,
        job_filter=(),
        max_retries=2,
        heartbeat_s=0.2,
        prune=prune,
        parent_pid=os.getppid(),
        redirect_output=False,
    )
    worker_main(task, q)
    return q


def _states(store: RunStore, job: JobSpec) -> list[str]:
    return [a.state for a in store.attempts(job.hash)]


def test_a_pack_gives_each_member_its_own_attempt_curve_checkpoints_and_log(
    tmp_path: Path, gradient_path: str
) -> None:
    store, jobs, runs = _setup(tmp_path, backprop=gradient_path)
    q = _work(store, runs)
    (claim,) = q.of(Claimed)
    assert [h for _, h in claim.jobs] == [j.hash for j in jobs]
    assert [(m.epoch) for m in q.of(Started)] == [0, 0]
    assert sorted(m.state for m in q.of(Ended)) == ["succeeded", "succeeded"]
    for job in jobs:
        (att,) = store.attempts(job.hash)
        assert att.state == "succeeded" and att.resumed_from_epoch is None and att.worker == "w0"
        assert_same_curve(store.epoch_metrics(att.id), reference_curve(job.config))
        arts = store.artifacts(att.id)
        assert [a.epoch for a in arts if a.kind == "checkpoint"] == [1, 2, 3]
        log = (runs / job.hash[:16] / "log.txt").read_text()
        assert f"starts from scratch; pack of 2; main and aux steps: {gradient_path} (" in log
        assert "epoch 3/3" in log and "succeeded" in log


def test_a_diverged_member_ends_diverged_while_the_rest_of_its_pack_goes_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    class Poisoned(PackTrainer):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            with torch.no_grad():
                self.agent.nets.critic.head.flat[1] = float("nan")  # member 1 (seed 1) only

    monkeypatch.setattr(pack_mod, "PackTrainer", Poisoned)
    store, jobs, runs = _setup(tmp_path)
    _work(store, runs)
    good, bad = (store.attempts(j.hash)[-1] for j in jobs)
    assert good.state == "succeeded" and sorted(store.epoch_metrics(good.id)) == [1, 2, 3]
    assert bad.state == "diverged" and "non-finite" in (bad.error or "")
    assert sorted(store.epoch_metrics(bad.id)) == [1]
    monkeypatch.undo()
    assert _work(store, runs).of(Claimed)[0].jobs == ()  # a divergence is a result: never rerun


def test_an_exception_fails_the_pack_with_its_traceback_and_retries_are_bounded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(self: PackTrainer, should_stop: Any = None) -> None:
        raise RuntimeError("boom in the trainer")

    monkeypatch.setattr(PackTrainer, "run", boom)
    store, jobs, runs = _setup(tmp_path, seeds=(0,))
    for _ in range(3):  # 1 try + max_retries=2
        assert _work(store, runs).of(Claimed)[0].jobs
    atts = store.attempts(jobs[0].hash)
    assert [a.state for a in atts] == ["failed"] * 3
    assert atts[-1].error == "RuntimeError: boom in the trainer"
    assert "Traceback" in (atts[-1].traceback or "") and "boom in the trainer" in (atts[-1].traceback or "")
    assert _work(store, runs).of(Claimed)[0].jobs == ()
    assert "boom in the trainer" in (runs / jobs[0].hash[:16] / "log.txt").read_text()


def _interrupt_after_epoch(monkeypatch: pytest.MonkeyPatch, epochs: int) -> None:
    original = PackTrainer._epoch

    def epoch(self: PackTrainer) -> None:
        if self.epoch >= epochs:
            raise KeyboardInterrupt
        original(self)

    monkeypatch.setattr(PackTrainer, "_epoch", epoch)


# two paths here, for time: tests/train/test_loop.py resumes on all four
@pytest.mark.parametrize(
    "gradient_path",
    [("manual", "c"), ("autograd", "torch")],
    indirect=True,
    ids=["manual-c", "autograd-torch"],
)
def test_ctrl_c_interrupts_the_pack_and_the_next_claim_resumes_it_from_its_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, gradient_path: str
) -> None:
    store, jobs, runs = _setup(tmp_path, backprop=gradient_path)
    _interrupt_after_epoch(monkeypatch, 1)
    _work(store, runs)
    assert [_states(store, j) for j in jobs] == [["interrupted"], ["interrupted"]]
    assert store.attempts(jobs[0].hash)[0].error == "interrupted by Ctrl-C"
    monkeypatch.undo()
    q = _work(store, runs)
    assert [m.epoch for m in q.of(Started)] == [1, 1]  # resumed as a pack
    for job in jobs:
        atts = store.attempts(job.hash)
        assert [a.state for a in atts] == ["interrupted", "succeeded"] and atts[1].resumed_from_epoch == 1
        assert_same_curve(store.epoch_metrics(atts[1].id), reference_curve(job.config))


def test_members_checkpointed_at_different_epochs_train_as_separate_groups(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store, jobs, runs = _setup(tmp_path)
    _interrupt_after_epoch(monkeypatch, 2)
    _work(store, runs, pack_max=1)  # seed 0 alone, stopped after epoch 2
    monkeypatch.undo()
    q = _work(store, runs, pack_max=2)  # seed 0 resumes at 2, seed 1 is new
    assert [m.epoch for m in q.of(Started)] == [2, 0]
    assert _states(store, jobs[0]) == ["interrupted", "succeeded"] and _states(store, jobs[1]) == [
        "succeeded"
    ]
    for job in jobs:
        assert_same_curve(store.epoch_metrics(store.attempts(job.hash)[-1].id), reference_curve(job.config))


def test_a_checkpoint_the_store_knows_nothing_of_is_not_trusted(tmp_path: Path) -> None:
    store, jobs, runs = _setup(tmp_path, seeds=(0,), epochs=2)
    _work(store, runs)
    other, _, _ = _setup(tmp_path, seeds=(0,), epochs=2, store_name="other.sqlite")  # same job folders
    q = _work(other, runs)
    assert [m.epoch for m in q.of(Started)] == [0]
    (att,) = other.attempts(jobs[0].hash)
    assert att.state == "succeeded"
    assert_same_curve(other.epoch_metrics(att.id), reference_curve(jobs[0].config))
    assert "is ahead of the store" in (runs / jobs[0].hash[:16] / "log.txt").read_text()


def test_prune_deletes_the_replay_of_a_succeeded_job_and_keeps_its_checkpoint(tmp_path: Path) -> None:
    store, jobs, runs = _setup(tmp_path, seeds=(0,), epochs=1)
    _work(store, runs, prune=True)
    folder = runs / jobs[0].hash[:16]
    assert (folder / "ckpt.pt").exists() and not list((folder / "replay").glob("*.bin"))
