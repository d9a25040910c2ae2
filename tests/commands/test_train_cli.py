"""`roboaux train` end to end: one job through the runner into the store, and its bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.db import RunStore, curves

runner = CliRunner()


def test_train_lands_in_the_store_and_a_rerun_finds_it_done(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'r.sqlite'}"
    args = [
        "train",
        "--env",
        "Pendulum-v1",
        "--aux",
        "caus",
        "--budget",
        "smoke",
        "--seed",
        "0",
        "--seed",
        "1",
        "--db",
        db,
        "--runs-dir",
        str(tmp_path / "runs"),
    ]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "2 succeeded" in first.output
    df = curves(study="train", keys=["rollout/return_history", "aux/critic/caus"], db=db)
    assert sorted(df["seed"].unique()) == [0, 1]
    assert sorted(df["epoch"].unique()) == [1, 2, 3]
    assert set(df["arm"]) == {"aux.apply_to=both aux.losses=caus norm.name=continuous"}
    again = runner.invoke(app, args)
    assert again.exit_code == 0, again.output
    with RunStore(db) as st:
        assert st.state_counts("train") == {"train": {"succeeded": 2}}
        assert all(len(st.attempts(h)) == 1 for h in st.job_states("train"))  # nothing ran twice


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--aux", "causs"], "unknown aux loss 'causs'; valid: caus"),
        (["--env", "HalfCheeta-v5"], "unknown gymnasium env 'HalfCheeta-v5'; did you mean: HalfCheetah-v5"),
        (["--set", "ddpg.taux=1"], "unknown config key 'ddpg.taux'; valid: ddpg.actor_lr"),
        (["--set", "ddpg.tau=fast"], "config key 'ddpg.tau' must be a finite number"),
        (["--budget", "huge"], "unknown budget 'huge'; valid: full, quick, smoke"),
        (["--norm", "l2"], "unknown normaliser 'l2'; valid: clip, continuous"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    db = tmp_path / "r.sqlite"
    res = runner.invoke(app, ["train", "--budget", "smoke", "--db", f"sqlite:///{db}", *args])
    assert res.exit_code == 2
    assert message in res.output
    assert "Traceback" not in res.output
    assert "train jobs" not in res.output and "job folders" not in res.output  # validated first
    assert not db.exists()  # nothing was created for a command that could not start


def test_an_unknown_kernel_path_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from roboaux_lab.agent import kernels

    monkeypatch.setenv("ROBOAUX_KERNELS", "cuda")
    kernels.reset()
    try:
        res = runner.invoke(app, ["train", "--budget", "smoke", "--db", f"sqlite:///{tmp_path / 'r.sqlite'}"])
    finally:
        kernels.reset()
    assert res.exit_code == 2
    assert "ROBOAUX_KERNELS='cuda' is not a kernel path; valid: c, torch" in res.output
    assert "Traceback" not in res.output


def test_without_a_compiler_training_says_so_once_and_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from roboaux_lab.agent import kernels

    monkeypatch.setenv("CC", "false")  # the workers inherit it: they take the torch path too
    monkeypatch.setenv("ROBOAUX_KERNEL_CACHE", str(tmp_path / "kernels"))
    monkeypatch.delenv("ROBOAUX_KERNELS", raising=False)
    kernels.reset()
    try:
        db = tmp_path / "r.sqlite"
        res = runner.invoke(app, ["train", "--budget", "smoke", "--epochs", "1", "--db", f"sqlite:///{db}"])
    finally:
        kernels.reset()
    assert res.exit_code == 0, res.output
    assert res.output.count("C kernels unavailable (false failed") == 1
    assert "1 succeeded" in res.output
