"""The smoke budget of ``individual-losses`` end to end through the ``roboaux`` CLI (MuJoCo envs).

The default run trains one env and one seed (6 jobs); the whole study (72 jobs) is marked slow.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from roboaux_lab.commands.study import default_studies_dir, study_app
from roboaux_lab.db import RunStore
from roboaux_lab.studies import expand, load_study, with_overrides

pytestmark = pytest.mark.mujoco


@pytest.fixture(scope="module")
def roboaux() -> typer.Typer:
    """The full ``roboaux`` app, with ``study`` registered (roboaux_lab.cli adds it itself)."""
    from roboaux_lab.cli import app

    if "study" not in [g.name for g in app.registered_groups]:
        app.add_typer(study_app, name="study")
    return app


def _smoke(roboaux: typer.Typer, tmp_path: Path, *narrow: str) -> None:
    url, runs = f"sqlite:///{tmp_path / 'store.sqlite'}", tmp_path / "runner"
    args = [
        "study",
        "run",
        "individual-losses",
        "--budget",
        "smoke",
        *narrow,
        "--db",
        url,
        "--runs-dir",
        str(runs),
    ]
    result = CliRunner().invoke(roboaux, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    spec = load_study("individual-losses", default_studies_dir())
    envs = narrow[narrow.index("--env") + 1].split(",") if "--env" in narrow else None
    seeds = [int(s) for s in narrow[narrow.index("--seeds") + 1].split(",")] if "--seeds" in narrow else None
    jobs = expand(with_overrides(spec, envs=envs, seeds=seeds, budget="smoke"))
    assert f"jobs: {len(jobs)} succeeded" in result.output
    store = RunStore(url)
    assert len(store.job_states("individual-losses@smoke")) == len(jobs)
    for job in jobs:
        (att,) = store.attempts(job.hash)
        assert att.state == "succeeded", att.error
        curve = store.epoch_metrics(att.id)
        assert sorted(curve) == [1, 2, 3]
        assert curve[3]["total/steps"] == 3 * 5 * 100 and math.isfinite(curve[3]["eval/return"])
        assert math.isfinite(curve[3]["rollout/return_history"])
        assert (runs / job.hash[:16] / "log.txt").exists()
    status = CliRunner().invoke(
        roboaux,
        ["study", "status", "individual-losses", "--budget", "smoke", *narrow, "--db", url],
        env={"COLUMNS": "200"},
    )
    assert status.exit_code == 0 and f"{len(jobs)} jobs: {len(jobs)} succeeded" in status.output


def test_individual_losses_smoke_budget_through_the_cli_one_env_one_seed(
    roboaux: typer.Typer, tmp_path: Path
) -> None:
    _smoke(roboaux, tmp_path, "--env", "HalfCheetah-v5", "--seeds", "0")


@pytest.mark.slow
def test_individual_losses_smoke_budget_through_the_cli_in_full(roboaux: typer.Typer, tmp_path: Path) -> None:
    _smoke(roboaux, tmp_path)
