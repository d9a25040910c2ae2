"""``--executor slurm|pbs``: the options' mapping onto dask-jobqueue's clusters, checked on the job
scripts they would submit (no batch system here), the walltime arithmetic, and the plain
alternative scripts/roboaux-worker.sbatch run with a stand-in ``roboaux`` and ``squeue``; in a slow
test, the whole ``--executor slurm`` path with a stand-in ``sbatch`` that runs each job script here."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from dask_helpers import dask_pg_server, pg_store

from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.executors.batch import cluster_kwargs, hms, jobs_for, margins, walltime_seconds
from roboaux_lab.runner.executors.options import BatchOptions

__all__ = ["dask_pg_server", "pg_store"]  # fixtures

OPTS = BatchOptions(
    cores=8,
    memory="32GB",
    walltime="1-02:00:00",
    partition="cpu",
    account="lab42",
    directives=("--gres=gpu:1",),
    prologue=("source /shared/roboaux/.venv/bin/activate",),
    python="/shared/roboaux/.venv/bin/python",
    interface="lo",
)


@pytest.mark.parametrize(
    ("text", "seconds"),
    [
        ("90", 5400),
        ("90:30", 5430),
        ("08:00:00", 28800),
        ("1-02", 93600),
        ("1-02:30", 95400),
        ("1-02:30:15", 95415),
    ],
)
def test_slurm_walltime_formats(text: str, seconds: int) -> None:
    assert walltime_seconds(text) == seconds


@pytest.mark.parametrize("text", ["8h", "", "1:2:3:4", "00:00:00", "-5"])
def test_a_bad_walltime_is_one_line(text: str) -> None:
    with pytest.raises(RunnerError, match="--walltime"):
        walltime_seconds(text)


def test_workers_stop_before_the_dask_worker_retires_before_the_walltime() -> None:
    for wall in (600.0, 3600.0, 8 * 3600.0):
        stop, retire = margins(wall)
        assert 0 < stop < retire < wall
        assert wall - stop == min(15 * 60.0, 0.25 * wall)
    assert jobs_for(10, 4) == 3 and jobs_for(8, 4) == 2 and jobs_for(1, 4) == 1
    assert hms(95415) == "26:30:15"


def _script(kind: str, opts: BatchOptions) -> str:
    dask_jobqueue = pytest.importorskip("dask_jobqueue")
    cls = dask_jobqueue.SLURMCluster if kind == "slurm" else dask_jobqueue.PBSCluster
    cluster = cls(**cluster_kwargs(opts, kind))  # its scheduler runs here, on loopback; nothing is queued
    try:
        return str(cluster.job_script())
    finally:
        cluster.close()


def test_slurm_options_land_in_the_job_script() -> None:
    script = _script("slurm", OPTS)
    lines = script.splitlines()
    wanted = ("-J roboaux", "-p cpu", "-A lab42", "--cpus-per-task=8", "-t 1-02:00:00", "--gres=gpu:1")
    for directive in wanted:
        assert f"#SBATCH {directive}" in lines, script
    assert any(ln.startswith("#SBATCH --mem=") for ln in lines)
    assert "source /shared/roboaux/.venv/bin/activate" in lines
    (worker,) = [ln for ln in lines if "distributed.cli.dask_worker" in ln]
    assert worker.startswith("/shared/roboaux/.venv/bin/python -m distributed.cli.dask_worker")
    _, retire = margins(walltime_seconds("1-02:00:00"))
    # one Dask worker per job with one thread per core (a slot each), retiring before the walltime
    assert "--nthreads 8" in worker and f"--lifetime {retire:.0f}s" in worker and "--interface lo" in worker


def test_pbs_options_land_in_the_job_script() -> None:
    opts = BatchOptions(cores=4, memory="8GB", walltime="90", partition="workq", account="lab42")
    lines = _script("pbs", opts).splitlines()
    assert "#PBS -q workq" in lines and "#PBS -A lab42" in lines
    assert "#PBS -l walltime=01:30:00" in lines  # PBS's own format
    assert any(ln.startswith("#PBS -l select=1:ncpus=4") for ln in lines)


def test_unset_partition_and_account_are_left_to_the_site_defaults() -> None:
    lines = _script("slurm", BatchOptions(cores=2)).splitlines()
    assert not [ln for ln in lines if ln.startswith(("#SBATCH -p", "#SBATCH -A"))]


def test_bad_cores_is_one_line() -> None:
    with pytest.raises(RunnerError, match="--job-cores must be at least 1"):
        cluster_kwargs(BatchOptions(cores=0))


SBATCH = Path(__file__).resolve().parents[2] / "scripts" / "roboaux-worker.sbatch"


def _fake_venv(tmp_path: Path, time_left: str) -> Path:
    """A venv whose `roboaux` prints its arguments and whose `squeue` reports ``time_left``."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").symlink_to(sys.executable)
    (venv / "bin" / "roboaux").write_text('#!/bin/sh\nfor a in "$@"; do echo "$a"; done\n')
    (venv / "bin" / "squeue").write_text(f'#!/bin/sh\necho "{time_left}"\n')
    for tool in ("roboaux", "squeue"):
        (venv / "bin" / tool).chmod(0o755)
    (venv / "bin" / "activate").write_text(f'PATH="{venv / "bin"}:$PATH"\n')
    return venv


@pytest.mark.parametrize(("left", "stop_after"), [("2:00:00", 6300), ("1-00:00:00", 85500), ("10:00", 60)])
def test_the_sbatch_script_runs_a_worker_that_stops_before_the_walltime(
    tmp_path: Path, left: str, stop_after: int
) -> None:
    env = {
        "PATH": os.environ["PATH"],
        "HOME": str(tmp_path),
        "ROBOAUX_DB": "postgresql+psycopg://roboaux@dbhost/roboaux",
        "ROBOAUX_RUNS": "/shared/runner",
        "ROBOAUX_VENV": str(_fake_venv(tmp_path, left)),
        "ROBOAUX_STUDY": "individual-losses",
        "SLURM_JOB_ID": "42",
    }
    out = subprocess.run(["bash", str(SBATCH)], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    args = out.stdout.split()
    assert args[:5] == ["worker", "--db", env["ROBOAUX_DB"], "--runs-dir", "/shared/runner"]
    assert args[args.index("--stop-after") + 1] == str(stop_after)
    assert args[args.index("--study") + 1] == "individual-losses"
    lines = SBATCH.read_text().splitlines()
    assert "#SBATCH --signal=B:TERM@600" in lines  # Slurm's own SIGTERM: the same clean stop


def test_the_sbatch_script_refuses_to_start_without_a_store(tmp_path: Path) -> None:
    env = {"PATH": os.environ["PATH"], "ROBOAUX_RUNS": "/shared/runner"}
    out = subprocess.run(["bash", str(SBATCH)], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and "set ROBOAUX_DB" in out.stderr


FAKE_SBATCH = """#!/bin/bash
# the job script runs at once, in the background, as its own session; its pid is the job id
script="${@: -1}"
setsid bash "$script" > "$FAKE_SLURM_DIR/job-$$.out" 2>&1 < /dev/null &
echo "Submitted batch job $!"
"""
FAKE_SCANCEL = '#!/bin/bash\nfor id in "$@"; do kill -TERM -- "-$id" 2>/dev/null; done\nexit 0\n'


@pytest.mark.slow
def test_executor_slurm_runs_a_study_on_batch_jobs_of_a_stand_in_sbatch(
    tmp_path: Path, pg_store: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The whole --executor slurm path, with an sbatch that runs each job script here at once."""
    from study_helpers import write_study

    from roboaux_lab.db import RunStore
    from roboaux_lab.runner import RunOptions
    from roboaux_lab.runner.executors import RemoteOptions, run_remote
    from roboaux_lab.studies import load_study

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("sbatch", FAKE_SBATCH), ("scancel", FAKE_SCANCEL), ("squeue", "#!/bin/sh\n")):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}:{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_SLURM_DIR", str(tmp_path))
    spec = load_study(write_study(tmp_path, "slurm", arms={"a": {}, "b": {"net.width": 12}}, epochs=3))
    batch = BatchOptions(cores=1, memory="2GB", walltime="00:30:00", interface="lo")
    remote = RemoteOptions(executor="slurm", idle_exit_s=3.0, poll_s=0.5, batch=batch)
    result = run_remote(spec, pg_store, RunOptions(workers=2, runs_dir=tmp_path / "runner"), remote)
    assert sorted(v.state for v in result.views) == ["succeeded", "succeeded"]
    jobs = sorted(tmp_path.glob("job-*.out"))
    assert len(jobs) == 2  # ceil(2 slots / 1 core) batch jobs
    with RunStore(pg_store) as store:
        workers = {store.attempts(v.job.hash)[-1].worker for v in result.views}
    assert all(w and w.startswith("dask:SLURMCluster-") for w in workers), workers
