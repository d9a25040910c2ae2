"""``roboaux study ... --profile P --set key=value``: both profiles side by side in one store, the
base overrides in the store name, and bad keys as one line with exit code 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from study_helpers import REPO_STUDIES, write_study
from typer.testing import CliRunner

from roboaux_lab.commands.study import study_app
from roboaux_lab.db import RunStore, runs

WIDE = {"COLUMNS": "250"}
ARMS = {
    "none": {"aux.losses": [], "norm.name": "none"},
    "initial": {"aux.losses": [], "norm.name": "initial"},  # the none job: initial cannot act
    "caus": {"aux.losses": ["caus"]},
}


def _run(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(study_app, list(args), env=WIDE)
    return result.exit_code, result.output


def test_a_study_runs_under_the_code_profile_beside_its_own(tmp_path: Path) -> None:
    path = write_study(tmp_path, "s", arms=ARMS, epochs=1)
    db, where = str(tmp_path / "store.sqlite"), ["--db", str(tmp_path / "store.sqlite")]
    code, out = _run("run", str(path), "--profile", "code", *where, "--workers", "1",
                     "--runs-dir", str(tmp_path / "runner"))  # fmt: skip
    assert code == 0, out
    assert "s+code: 2 jobs on 1 worker" in out and "jobs: 2 succeeded" in out
    df = runs(study="s+code", db=db)
    assert sorted(df["arm"]) == ["caus", "initial", "none"]  # the shared job fills both arms
    assert set(df["fidelity.profile"]) == {"code"} and set(df["norm.eps"]) == {1e-9}
    assert df[df["arm"] == "initial"]["job"].item() == df[df["arm"] == "none"]["job"].item()

    code, out = _run("plan", str(path), "--profile", "code", *where)
    assert code == 0, out
    assert "s+code against" in out and "nothing to run: all 2 jobs are done" in out
    assert [line.split()[1] for line in out.splitlines() if line.strip().startswith("Pendulum-v1")] == [
        "none",
        "initial",
        "caus",
    ]
    code, out = _run("plan", str(path), *where)  # the file's own profile: not run yet
    assert code == 0 and "would run 2 of 2 jobs" in out, out
    code, out = _run("status", str(path), "--profile", "code", *where)
    assert code == 0 and "s+code in" in out and "2 jobs: 2 succeeded" in out, out
    assert sorted(RunStore(f"sqlite:///{db}").job_states("s+code").values()) == ["succeeded"] * 2


def test_set_changes_the_base_and_the_store_name(tmp_path: Path) -> None:
    path = write_study(tmp_path, "s", arms=ARMS)
    where = ["--db", str(tmp_path / "none.sqlite")]
    code, out = _run("status", str(path), "--set", "ddpg.gamma=0.9", "--set", "aux.lam=5", *where)
    assert code == 0, out
    assert "s[aux.lam=5,ddpg.gamma=0.9] in" in out
    assert f"2 jobs left to run: roboaux study run {path} --set aux.lam=5 --set ddpg.gamma=0.9" in out
    code, out = _run("show", str(path), "--set", "ddpg.gamma=0.9", "--profile", "code")
    assert code == 0, out
    assert "3 arms x 1 env x 1 seed = 2 jobs (stored as study 's+code[ddpg.gamma=0.9]')" in out
    assert "--set: ddpg.gamma = 0.9" in out and "profile code" in out
    assert "arm 'initial' runs the jobs of 'none'" in out


@pytest.mark.parametrize("command", ["show", "plan", "run", "status", "prune"])
def test_an_unknown_set_key_or_profile_is_one_line_and_exit_code_2(tmp_path: Path, command: str) -> None:
    common = ["actor-critic", "--studies-dir", str(REPO_STUDIES)]
    if command != "show":
        common += ["--db", str(tmp_path / "x.sqlite")]
    for extra, message in [
        (
            ["--set", "ddpg.taux=1"],
            "error: --set 'ddpg.taux': unknown config key; valid: env.kwargs, net.width",
        ),
        (["--set", "ddpg.tau"], "error: --set 'ddpg.tau': expected key=value"),
        (["--profile", "tf"], "error: --profile: unknown profile 'tf'; valid: thesis, code"),
    ]:
        code, out = _run(command, *common, *extra)
        assert code == 2, out
        assert out.strip().splitlines() == [out.strip()] and out.startswith(message), out
    assert not (tmp_path / "x.sqlite").exists()
