"""Crash: the host of one of two ``roboaux worker`` processes dies mid-job (SIGKILL of its whole
process group); its lease expires on the store's clock, the other worker reaps it and resumes the
job from its checkpoint, every epoch stored exactly once; the dead worker's token is refused."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from runner_helpers import assert_same_curve, reference_curve, wait_for, worker_process
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import AttemptRecord, LeaseLostError, RunStore, StoreError, init_db
from roboaux_lab.runner.settle import process_gone
from roboaux_lab.studies import JobSpec, expand, load_study

EPOCHS = 10


def checkpointed(store: RunStore, job: JobSpec, epoch: int) -> AttemptRecord | None:
    """The job's running attempt once it recorded a checkpoint at ``epoch`` or later."""
    try:
        atts = store.attempts(job.hash)
        if not atts or atts[-1].state != "running":
            return None
        arts = store.artifacts(atts[-1].id)
    except StoreError:
        return None
    return atts[-1] if any(a.kind == "checkpoint" and (a.epoch or 0) >= epoch for a in arts) else None


def test_a_dead_hosts_lease_expires_and_another_worker_resumes_its_job(tmp_path: Path) -> None:
    url = init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")
    path = write_study(tmp_path, "crash", arms={"caus": {"aux.losses": ["caus"]}}, epochs=EPOCHS)
    (job,) = expand(load_study(path))
    assert CliRunner().invoke(study_app, ["submit", str(path), "--db", url]).exit_code == 0
    common = ["--db", url, "--runs-dir", str(tmp_path / "runs"), "--heartbeat", "0.5", "--lease", "3"]
    # "another host": its pids mean nothing here, so only the lease can free its job
    a = worker_process([*common, "--label", "a", "--host", "host-a"], tmp_path)
    store = RunStore(url)
    b = None
    try:
        att = wait_for("a checkpoint at epoch 2", lambda: checkpointed(store, job, 2))
        b = worker_process([*common, "--label", "b", "--max-jobs", "1", "--poll", "0.3"], tmp_path)
        os.killpg(a.pid, signal.SIGKILL)  # the host dies: the worker and its training child at once
        a.wait(timeout=30)
        killed_at = store.last_epoch(att.id)
        assert killed_at is not None and 2 <= killed_at < EPOCHS
        out, _ = b.communicate(timeout=180)
    finally:
        for p in (a, b):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
    assert b.returncode == 0, out
    assert att.pid is not None and process_gone(att.pid, att.started_at)  # no orphan kept the lease
    lost, done = store.attempts(job.hash)
    assert (lost.state, lost.host, lost.worker) == ("lost", "host-a", "a")
    assert f"no heartbeat for 3 s after epoch {killed_at}" in (lost.error or ""), lost.error
    assert (done.state, done.worker) == ("succeeded", "b")
    assert done.resumed_from_epoch is not None and killed_at - 1 <= done.resumed_from_epoch <= killed_at
    assert "reaped 1 attempt(s)" in out and "succeeded: Pendulum-v1 caus seed 0" in out
    assert_same_curve(store.epoch_metrics(done.id), reference_curve(job.config))  # each epoch once
    log = (tmp_path / "runs" / job.hash[:16] / "log.txt").read_text()
    assert f"resumes after epoch {done.resumed_from_epoch}" in log

    before = store.epoch_metrics(done.id)
    with pytest.raises(LeaseLostError, match="it is lost"):  # the dead worker's lease, were it to wake
        store.log_epoch(lost.id, killed_at + 1, {"rollout/return_history": 0.0}, token=lost.lease_token)
    assert store.epoch_metrics(done.id) == before
