"""How a ``roboaux worker`` stops: --stop-after and SIGTERM at an epoch boundary (checkpointed,
released as interrupted, exit 0); a stop request in the store ends the member ``pruned`` at its
next epoch boundary; a recorded checkpoint out of reach is released and left for others."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

from runner_helpers import wait_for, worker_process
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import AttemptRecord, RunStore, StoreError, init_db
from roboaux_lab.studies import JobSpec, expand, load_study
from roboaux_lab.train import checkpoint as ckpt

LONG = 60  # epochs: far more than any of these tests lets a job train
WIDE = {"COLUMNS": "200"}


def _submit(tmp_path: Path, seeds: tuple[int, ...] = (0,)) -> tuple[str, Path, list[JobSpec]]:
    url = init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")
    path = write_study(tmp_path, "stops", arms={"caus": {"aux.losses": ["caus"]}}, seeds=seeds, epochs=LONG)
    result = CliRunner().invoke(study_app, ["submit", str(path), "--db", url])
    assert result.exit_code == 0, result.output
    return url, path, expand(load_study(path))


def _running(store: RunStore, job: JobSpec, epoch: int) -> AttemptRecord | None:
    try:
        atts = store.attempts(job.hash)
        if atts and atts[-1].state == "running" and (store.last_epoch(atts[-1].id) or 0) >= epoch:
            return atts[-1]
    except StoreError:
        pass
    return None


def _at_an_epoch_boundary(store: RunStore, att: AttemptRecord, folder: Path) -> int:
    """The attempt's last stored epoch, which its checkpoint (file and record) also holds."""
    last = store.last_epoch(att.id)
    assert last is not None
    assert int(ckpt.load_member(folder)["epoch"]) == last
    assert max(a.epoch or 0 for a in store.artifacts(att.id)) == last
    return last


def test_stop_after_and_sigterm_stop_at_an_epoch_boundary_and_exit_0(tmp_path: Path) -> None:
    url, _, (job,) = _submit(tmp_path)
    args = ["--db", url, "--runs-dir", str(tmp_path / "runs"), "--heartbeat", "0.5"]
    started = time.monotonic()
    out, _ = worker_process([*args, "--stop-after", "6"], tmp_path).communicate(timeout=120)
    assert "exiting: --stop-after 6 s reached; 1 job(s) in 1 pack(s)" in out, out
    assert time.monotonic() - started < 60
    store, folder = RunStore(url), tmp_path / "runs" / job.hash[:16]
    (first,) = store.attempts(job.hash)
    assert first.state == "interrupted", (first.state, first.error)
    assert first.error == "interrupted: --stop-after reached; resumes from its checkpoint"
    stopped_at = _at_an_epoch_boundary(store, first, folder)

    proc = worker_process(args, tmp_path)
    try:
        att = wait_for("the resumed job", lambda: _running(store, job, stopped_at + 1))
        proc.send_signal(signal.SIGTERM)  # what a batch system sends at its walltime
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0 and "exiting: SIGTERM" in out, out
    second = store.attempts(job.hash)[-1]
    assert (second.id, second.state, second.resumed_from_epoch) == (att.id, "interrupted", stopped_at)
    assert second.error == "interrupted by SIGTERM at an epoch boundary; resumes from its checkpoint"
    assert _at_an_epoch_boundary(store, second, folder) > stopped_at
    assert sum(a.state == "failed" for a in store.attempts(job.hash)) == 0  # no retry counted


def test_a_stop_request_ends_a_running_member_pruned_at_its_next_epoch_boundary(tmp_path: Path) -> None:
    url, path, jobs = _submit(tmp_path, seeds=(0, 1))
    pruned, mate = jobs
    args = ["--db", url, "--runs-dir", str(tmp_path / "runs"), "--label", "w7", "--max-jobs", "2"]
    proc = worker_process([*args, "--pack", "2"], tmp_path)
    store = RunStore(url)
    try:
        att = wait_for("the pack", lambda: _running(store, pruned, 1))
        status = CliRunner().invoke(study_app, ["status", str(path), "--db", url], env=WIDE)
        assert status.exit_code == 0, status.output
        line = next(x for x in status.output.splitlines() if x.strip().startswith(socket.gethostname()))
        assert line.split()[:4] == [socket.gethostname(), "w7", str(att.pid), "2"]  # host, worker, pid, pack
        assert "ago" in line  # its last heartbeat
        requested_at = store.last_epoch(att.id) or 0
        assert store.request_stop([pruned.hash]) == 1
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, out
    end = store.attempts(pruned.hash)[-1]
    assert end.state == "pruned" and (end.error or "").startswith("pruned: its stop was requested")
    last = _at_an_epoch_boundary(store, end, tmp_path / "runs" / pruned.hash[:16])
    assert requested_at <= last <= requested_at + 2  # the next epoch boundary, not the job's end
    other = store.attempts(mate.hash)[-1]
    assert (other.state, other.error) == (
        "interrupted",
        "interrupted: a pack mate was pruned; resumes from its checkpoint",
    )
    assert store.runnable_jobs("stops") == [mate.hash]
    status = CliRunner().invoke(study_app, ["status", str(path), "--db", url], env=WIDE)
    assert "1 interrupted, 1 pruned" in status.output and "1 pruned, 0 stopping" in status.output
    plan = CliRunner().invoke(study_app, ["plan", str(path), "--db", url], env=WIDE)
    assert "pruned" in plan.output, plan.output
    store.clear_stop([pruned.hash])
    (again,) = store.claim_next("stops", "t", os.getpid(), "h", order=[pruned.hash])
    assert again.resumed_from_epoch == last and again.checkpoint_epoch == last  # resumable, kept


def test_a_checkpoint_out_of_reach_is_released_and_left_for_others(tmp_path: Path) -> None:
    url, path, (job,) = _submit(tmp_path)
    store = RunStore(url)
    elsewhere = tmp_path / "other-host-disk" / job.hash[:16]
    elsewhere.mkdir(parents=True)
    (first,) = store.claim_next("stops", "w", 1, "other-host")
    store.log_epoch(first.attempt_id, 1, {"rollout/return_history": 1.0})
    (elsewhere / "ckpt.pt").write_bytes(b"a checkpoint on a disk this host cannot see")
    store.add_artifact(first.attempt_id, "checkpoint", elsewhere / "ckpt.pt", 1)
    store.finish_attempt(first.attempt_id, "interrupted")
    (elsewhere / "ckpt.pt").unlink()

    runs = tmp_path / "runs"
    proc = worker_process(["--db", url, "--runs-dir", str(runs), "--idle-exit", "1"], tmp_path)
    out, _ = proc.communicate(timeout=120)
    assert f"released Pendulum-v1 caus seed 0: its checkpoint {elsewhere / 'ckpt.pt'} (epoch 1) is not" in out
    assert "left for a worker that can reach it" in out and "exiting: idle for 1 s; 0 job(s)" in out, out
    released = store.attempts(job.hash)[-1]
    assert released.state == "interrupted" and (released.error or "").startswith("released: its checkpoint")
    assert store.last_epoch(released.id) == 1 and store.runnable_jobs("stops") == [job.hash]  # not retried
    assert not (runs / job.hash[:16]).exists()  # never restarted blind in a folder of its own

    pool = CliRunner().invoke(study_app, ["run", str(path), "--db", url, "--runs-dir", str(runs)], env=WIDE)
    assert pool.exit_code == 0 and "released: its checkpoint" in pool.output, pool.output
    assert [a.state for a in store.attempts(job.hash)] == ["interrupted"] * 3


def test_a_second_sigterm_stops_at_once_but_not_one_that_comes_with_the_first() -> None:
    from roboaux_lab.runner.remote import SIGTERM_AGAIN_S, stops_now

    assert not stops_now(None, 100.0)  # the first: stop at the epoch boundary
    assert not stops_now(100.0, 100.0 + SIGTERM_AGAIN_S / 4)  # with the first (a dead Dask worker)
    assert stops_now(100.0, 100.0 + SIGTERM_AGAIN_S)  # a second, later: at once, as Ctrl-C
