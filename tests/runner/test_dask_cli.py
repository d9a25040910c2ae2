"""``study run --executor ...`` bad input: one red line, exit code 2, before the run's header, with
nothing submitted, claimed or created (the SQLite file is not even made)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from study_helpers import write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.runner import RunOptions
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors import RemoteOptions, run_remote
from roboaux_lab.studies import load_study

PG = "postgresql+psycopg://roboaux@127.0.0.1:1/roboaux"  # never reached: refused before


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--executor", "ray"], "--executor must be one of local, dask, slurm, pbs, got 'ray'"),
        (["--executor", "dask"], "--executor dask needs --scheduler tcp://HOST:8786"),
        (["--executor", "dask", "--scheduler", "http://h:8786"], "give a Dask scheduler address"),
        (["--executor", "dask", "--scheduler", "tcp://h"], "give a host and a port"),
        (
            ["--executor", "dask", "--scheduler", "tcp://h:1", "--db", "mysql://u@h/db"],
            "unsupported database",
        ),
        (["--executor", "slurm"], "--executor slurm needs a PostgreSQL store"),
        (["--executor", "pbs"], "--executor pbs needs a PostgreSQL store"),
        (["--executor", "slurm", "--db", PG, "--walltime", "8h"], "--walltime '8h': give HH:MM:SS"),
        (["--executor", "slurm", "--db", PG, "--job-cores", "0"], "--job-cores must be at least 1"),
        (["--scheduler", "tcp://h:8786"], "--scheduler is for --executor dask, not local"),
        (["--executor", "dask", "--scheduler", "tcp://h:1", "--partition", "cpu"], "--partition is for"),
        (["--idle-exit", "5"], "--idle-exit is for the remote executors"),
        (["--executor", "dask", "--scheduler", "tcp://h:1", "--idle-exit", "0"], "--idle-exit must be more"),
    ],
)
def test_bad_executor_input_is_one_red_line_and_creates_nothing(
    tmp_path: Path, args: list[str], message: str
) -> None:
    path = write_study(tmp_path, "s", arms={"a": {}})
    db = tmp_path / "store.sqlite"
    argv = ["run", str(path), "--runs-dir", str(tmp_path / "runner"), *args]
    if "--db" not in args:
        argv += ["--db", str(db)]
    result = CliRunner().invoke(study_app, argv, env={"COLUMNS": "200"})
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and message in result.output, result.output
    assert "Traceback" not in result.output and " jobs on " not in result.output
    assert not db.exists() and not (tmp_path / "runner").exists()


def test_an_unreachable_scheduler_is_one_line_and_nothing_is_submitted(tmp_path: Path) -> None:
    spec = load_study(write_study(tmp_path, "s", arms={"a": {}}))
    db = tmp_path / "store.sqlite"
    address = f"tcp://127.0.0.1:{_free_port()}"
    remote = RemoteOptions(scheduler=address, connect_timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(RunnerError, match=f"cannot reach the Dask scheduler at {address}") as info:
        run_remote(spec, f"sqlite:///{db}", RunOptions(runs_dir=tmp_path / "runner"), remote)
    assert time.monotonic() - t0 < 30
    assert "\n" not in str(info.value)
    assert not db.exists()
