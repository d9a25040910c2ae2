"""The remote executors' input checks and the slot task's plumbing (no cluster): a bad scheduler
address or store URL is one line; the task runs ``python -m roboaux_lab ARGS``, returns its exit and
output, and ties the worker's life to its Dask worker's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from runner_helpers import wait_for

from roboaux_lab import __version__
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors.options import (
    check_executor,
    check_hosts_local,
    check_scheduler,
    check_store_url,
)
from roboaux_lab.runner.executors.task import GUARD, WorkerSlot, run_slot


@pytest.mark.parametrize("address", ["tcp://10.0.0.5:8786", "tls://sched.lab:8786", "tcp://[::1]:8786"])
def test_scheduler_addresses_that_reach_another_process(address: str) -> None:
    assert check_scheduler(address) == address


@pytest.mark.parametrize(
    ("address", "why"),
    [
        (None, "needs --scheduler"),
        ("", "needs --scheduler"),
        ("http://sched:8786", "give a Dask scheduler address"),
        ("inproc://x", "give a Dask scheduler address"),
        ("sched:8786", "give a Dask scheduler address"),
        ("tcp://sched", "give a host and a port"),
        ("tcp://:8786", "give a host and a port"),
        ("tcp://sched:port", "give a host and a port"),
    ],
)
def test_bad_scheduler_addresses_are_one_line(address: str | None, why: str) -> None:
    with pytest.raises(RunnerError, match=why) as info:
        check_scheduler(address)
    assert "\n" not in str(info.value)


def test_store_urls_for_remote_workers() -> None:
    assert check_store_url("postgresql+psycopg://u@db/roboaux", "slurm") is False
    assert check_store_url("sqlite:////tmp/x.sqlite", "dask") is True  # then checked per worker host
    with pytest.raises(RunnerError, match="needs a PostgreSQL store"):
        check_store_url("sqlite:////tmp/x.sqlite", "slurm")
    with pytest.raises(RunnerError, match="needs a PostgreSQL store"):
        check_store_url("sqlite:////tmp/x.sqlite", "pbs")
    with pytest.raises(RunnerError, match="unsupported database 'mysql'") as info:
        check_store_url("mysql://u:secret@db/roboaux", "dask")
    assert "secret" not in str(info.value)
    with pytest.raises(RunnerError, match="--executor must be one of local, dask, slurm, pbs"):
        check_executor("ray")


def test_sqlite_with_dask_workers_on_other_hosts_is_refused() -> None:
    check_hosts_local({"tcp://127.0.0.1:1": "here", "tcp://127.0.0.1:2": "here"}, "here")
    with pytest.raises(RunnerError, match=r"Dask workers run on other hosts \(node7\)"):
        check_hosts_local({"tcp://127.0.0.1:1": "here", "tcp://10.0.0.7:2": "node7"}, "here")


def test_a_slot_runs_the_cli_in_a_subprocess_and_returns_its_exit_and_output(tmp_path: Path) -> None:
    out = run_slot(WorkerSlot(("--version",), "no-such-event", log_dir=str(tmp_path / "workers")))
    assert (out.code, out.stopped) == (0, False)
    assert out.pid is not None and out.pid != os.getpid()
    assert out.tail.strip() == __version__
    assert out.log is not None and Path(out.log).parent == tmp_path / "workers"
    assert Path(out.log).read_text().strip() == __version__  # its whole output, kept in the runs folder
    bad = run_slot(WorkerSlot(("no-such-command",), "no-such-event", log_dir=str(tmp_path / "workers")))
    assert bad.code not in (0, None) and "no-such-command" in bad.tail
    assert len(list((tmp_path / "workers").iterdir())) == 2


def test_a_slot_refuses_a_sqlite_store_on_another_host_and_a_passed_deadline() -> None:
    out = run_slot(WorkerSlot(("--version",), "e", sqlite_host="some-other-host"))
    assert out.code is None and out.pid is None and "SQLite file on some-other-host" in out.tail
    late = run_slot(WorkerSlot(("--version",), "e", deadline_s=1.0))  # this process is older than that
    assert late.code is None and late.declined and "before this slot's deadline" in late.tail


def test_the_worker_gets_sigterm_when_its_dask_worker_dies(tmp_path: Path) -> None:
    # a stand-in Dask worker starts a stand-in `roboaux worker` through the guard, then is SIGKILLed
    mark = tmp_path / "terminated"
    child = textwrap.dedent(f"""
        import signal, sys, time
        def stop(*_):
            open({str(mark)!r}, "w").write("clean stop")
            sys.exit(0)
        signal.signal(signal.SIGTERM, stop)
        open({str(tmp_path / "started")!r}, "w").close()
        time.sleep(60)
    """)
    parent = textwrap.dedent(f"""
        import os, subprocess, sys, time
        subprocess.Popen([sys.executable, "-c", {GUARD!r}, str(os.getpid()), sys.executable, "-c", {child!r}])
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", parent])
    try:
        wait_for("the worker to start", (tmp_path / "started").exists, timeout=30)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert wait_for("the worker's clean stop", lambda: mark.exists() and mark.read_text(), timeout=30)


def test_the_store_url_reaches_the_worker_in_its_environment_not_its_command_line(tmp_path: Path) -> None:
    show = "import os, sys; print(os.environ.get('ROBOAUX_DB')); print(sys.argv[1:])"
    url = "postgresql+psycopg://roboaux:secret@db/roboaux"
    out = run_slot(
        WorkerSlot(
            ("worker", "--db", url, "--study", "s"),
            "e",
            log_dir=str(tmp_path),
            command=(sys.executable, "-c", show),
        )
    )
    env_line, argv_line = out.tail.splitlines()
    assert env_line == url
    assert argv_line == "['worker', '--study', 's']"  # what ps and the attempt's recorded command see
