"""Crashes: a worker killed with SIGKILL mid-job, a whole pool killed (a reboot), and Ctrl-C.

Each time the job resumes from its checkpoint, and its stored curve has every epoch exactly once and
equals an uninterrupted run's.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from runner_helpers import assert_same_curve, cli_process, reference_curve, wait_for
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import AttemptRecord, RunStore, StoreError
from roboaux_lab.runner.pool import process_gone
from roboaux_lab.studies import JobSpec, expand, load_study

EPOCHS = 6


def _setup(tmp_path: Path) -> tuple[Path, JobSpec, str, Path]:
    path = write_study(tmp_path, "crash", arms={"caus": {"aux.losses": ["caus"]}}, epochs=EPOCHS)
    (job,) = expand(load_study(path))
    return path, job, f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "runner"


def _checkpointed(store: RunStore, job: JobSpec, epoch: int = 2) -> AttemptRecord | None:
    """The job's running attempt once it has a checkpoint at ``epoch`` or later."""
    try:
        atts = store.attempts(job.hash)
        if not atts or atts[-1].state != "running":
            return None
        arts = store.artifacts(atts[-1].id)
    except StoreError:  # the coordinator has not created the store yet
        return None
    return atts[-1] if any(a.kind == "checkpoint" and (a.epoch or 0) >= epoch for a in arts) else None


def _run_args(path: Path, url: str, runs: Path) -> list[str]:
    return ["run", str(path), "--db", url, "--runs-dir", str(runs), "--workers", "1"]


def _assert_resumed(store: RunStore, job: JobSpec, first: str, killed_at: int) -> AttemptRecord:
    atts = store.attempts(job.hash)
    assert [a.state for a in atts] == [first, "succeeded"], [(a.state, a.error) for a in atts]
    resumed = atts[1].resumed_from_epoch
    assert resumed is not None and killed_at - 1 <= resumed <= killed_at  # at most one epoch lost
    assert_same_curve(store.epoch_metrics(atts[1].id), reference_curve(job.config))
    return atts[0]


def test_a_killed_pool_resumes_from_its_checkpoint_when_the_study_runs_again(tmp_path: Path) -> None:
    path, job, url, runs = _setup(tmp_path)
    proc = cli_process(_run_args(path, url, runs), tmp_path, start_new_session=True)
    store = RunStore(url)
    try:
        att = wait_for("a checkpoint", lambda: _checkpointed(store, job))
        status = CliRunner().invoke(study_app, ["status", str(path), "--db", url], env={"COLUMNS": "200"})
        print(status.output)
        assert status.exit_code == 0, status.output
        assert "running job" in status.output and "Pendulum-v1 caus seed 0" in status.output
    finally:
        proc.kill()  # SIGKILL the coordinator, then its worker: a crash, or a reboot
        proc.wait()
    assert att.pid is not None
    os.kill(att.pid, signal.SIGKILL)
    wait_for("the worker to die", lambda: process_gone(att.pid, att.started_at))  # type: ignore[arg-type]
    killed_at = store.last_epoch(att.id)
    assert killed_at is not None and 2 <= killed_at < EPOCHS

    again = CliRunner().invoke(study_app, _run_args(path, url, runs))
    assert again.exit_code == 0, again.output
    lost = _assert_resumed(store, job, "lost", killed_at)
    assert (lost.error or "").startswith("lost: process")
    assert "resumes after epoch" in (runs / job.hash[:16] / "log.txt").read_text()


def test_a_worker_killed_mid_job_is_resumed_by_the_same_run(tmp_path: Path) -> None:
    path, job, url, runs = _setup(tmp_path)
    proc = cli_process(_run_args(path, url, runs), tmp_path, start_new_session=True)
    store = RunStore(url)
    try:
        att = wait_for("a checkpoint", lambda: _checkpointed(store, job))
        assert att.pid is not None
        os.kill(att.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    lost = _assert_resumed(store, job, "lost", store.last_epoch(att.id) or 0)
    assert "was killed by SIGKILL after epoch" in (lost.error or "")
    assert "lost" in out and "succeeded" in out


def test_ctrl_c_stops_cleanly_and_the_next_run_continues_where_it_stopped(tmp_path: Path) -> None:
    path, job, url, runs = _setup(tmp_path)
    proc = cli_process(_run_args(path, url, runs), tmp_path, start_new_session=True)
    store = RunStore(url)
    try:
        att = wait_for("a checkpoint", lambda: _checkpointed(store, job))
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole process group
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, out
    assert "interrupted" in out and "Traceback" not in out
    (stopped,) = store.attempts(job.hash)
    assert stopped.state == "interrupted"
    again = CliRunner().invoke(study_app, _run_args(path, url, runs))
    assert again.exit_code == 0, again.output
    _assert_resumed(store, job, "interrupted", store.last_epoch(att.id) or 0)


@pytest.mark.parametrize("code", [-signal.SIGKILL, -signal.SIGSEGV, 1])
def test_exit_descriptions(code: int) -> None:
    from roboaux_lab.runner.pool import describe_exit

    assert describe_exit(code) in ("was killed by SIGKILL", "was killed by SIGSEGV", "exited with code 1")
