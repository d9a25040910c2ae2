"""Exclusivity: three ``roboaux worker`` processes on one store (SQLite and PostgreSQL) pull 40
jobs of a submitted study; each job runs exactly once and none is lost."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from runner_helpers import worker_process
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import RunStore, init_db
from roboaux_lab.studies import expand, load_study

JOBS = 40


@pytest.fixture(params=["sqlite", "postgresql"])
def url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "postgresql":
        return str(request.getfixturevalue("pg_url"))
    return init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")


def test_three_workers_run_each_of_40_jobs_exactly_once(url: str, tmp_path: Path) -> None:
    path = write_study(tmp_path, "forty", arms={"no aux": {"aux.losses": []}}, seeds=range(JOBS), epochs=1)
    jobs = expand(load_study(path))
    sub = CliRunner().invoke(study_app, ["submit", str(path), "--db", url], env={"COLUMNS": "300"})
    assert sub.exit_code == 0, sub.output
    assert f"{JOBS} jobs, {JOBS} new, 0 already there; {JOBS} to run" in sub.output
    args = ["--db", url, "--runs-dir", str(tmp_path / "runs"), "--idle-exit", "2", "--poll", "0.3"]
    args += ["--pack", "7", "--workers", "3"]  # 6 packs for 3 workers: each claims again
    procs = [worker_process([*args, "--label", f"w{i}"], tmp_path) for i in range(3)]
    outs = []
    for p in procs:
        out, _ = p.communicate(timeout=300)
        outs.append(out)
        assert p.returncode == 0, out
    claim = re.compile(r"claimed \d+ job\(s\) of forty \(pid \d+\): (.*)")
    claimed = [label for out in outs for line in claim.findall(out) for label in line.split(", ")]
    assert sorted(claimed) == sorted(j.label for j in jobs)  # every job claimed once, by one worker
    store = RunStore(url)
    workers = set()
    for j in jobs:
        (att,) = store.attempts(j.hash)  # exactly one attempt: never claimed twice, never retried
        assert att.state == "succeeded", (att.state, att.error)
        assert list(store.epoch_metrics(att.id)) == [1]
        workers.add(att.worker)
    assert len(workers) >= 2, workers  # they really ran side by side
    assert all("exiting: idle for 2 s" in out for out in outs)
