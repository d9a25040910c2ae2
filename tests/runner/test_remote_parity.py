"""Parity: a study run by the local pool (``study run``) and by two ``roboaux worker`` processes on
a submitted copy gives identical curves, job for job and epoch for epoch."""

from __future__ import annotations

from pathlib import Path

from runner_helpers import TIMING, worker_process
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import curves

WIDE = {"COLUMNS": "200"}


def _curves(url: str) -> list[tuple[object, ...]]:
    df = curves(study="parity", db=url)
    df = df[~df["key"].str.startswith(TIMING)]
    cols = ["arm", "env", "seed", "job", "epoch", "key", "value"]
    return sorted(map(tuple, df[cols].itertuples(index=False)), key=repr)


def test_the_pool_and_two_workers_store_identical_curves(tmp_path: Path) -> None:
    arms = {"no aux": {"aux.losses": []}, "caus": {"aux.losses": ["caus"]}}
    path = write_study(tmp_path, "parity", arms=arms, seeds=(0, 1), epochs=2)
    pool_url, workers_url = (f"sqlite:///{tmp_path / n}" for n in ("pool.sqlite", "workers.sqlite"))
    run = ["run", str(path), "--db", pool_url, "--runs-dir", str(tmp_path / "pool"), "--workers", "2"]
    pool = CliRunner().invoke(study_app, run, env=WIDE)
    assert pool.exit_code == 0 and "jobs: 4 succeeded" in pool.output, pool.output

    assert CliRunner().invoke(study_app, ["submit", str(path), "--db", workers_url]).exit_code == 0
    args = ["--db", workers_url, "--runs-dir", str(tmp_path / "w"), "--workers", "2", "--pack", "2"]
    procs = [worker_process([*args, "--label", f"w{i}", "--idle-exit", "2", "--poll", "0.3"], tmp_path)
             for i in range(2)]  # fmt: skip
    for p in procs:
        out, _ = p.communicate(timeout=180)
        assert p.returncode == 0, out
    by_pool, by_workers = _curves(pool_url), _curves(workers_url)
    assert len(by_pool) > 4 * 2 * 10  # every job, every epoch, every key
    assert by_workers == by_pool
