"""`roboaux report claims` through Typer's CliRunner: the table, the files, missing runs, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest
from claims_helpers import build_known
from typer.testing import CliRunner

from roboaux_lab.commands.report import report_app
from roboaux_lab.db import init_db

runner = CliRunner()


@pytest.fixture(scope="module")
def known(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_known(init_db(f"sqlite:///{tmp_path_factory.mktemp('cli') / 'claims.sqlite'}"))


def invoke(*args: str):
    return runner.invoke(report_app, list(args), catch_exceptions=False, env={"COLUMNS": "250"})


def test_claims_prints_the_verdicts_and_writes_the_files(known: str, tmp_path: Path) -> None:
    res = invoke("claims", "--db", known, "--budget", "smoke", "--reps", "500", "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert (
        "(profile thesis; 7 supported, 1 contradicted, 7 inconclusive, 18 missing, 6 not scored)"
        in res.output
    )
    lines = {line.split("│")[1].strip(): line for line in res.output.splitlines() if line.count("│") > 8}
    assert "supported" in lines["fig5/Ant/prop"] and "100.0 [" in lines["fig5/Ant/prop"]
    assert "contradicted" in lines["fig5/HalfCheetah/caus"]
    assert "inconclusive" in lines["fig5/Humanoid/caus"] and "missing" in lines["fig4/actor"]
    assert f"wrote {tmp_path / 'claims.md'}" in res.output and (tmp_path / "claims.csv").exists()
    assert (
        "missing: actor-critic: no runs in the store (5 claims, figure4); "
        "run roboaux study run actor-critic --budget smoke" in res.output
    )


def test_claims_without_runs_exits_1_and_bad_input_exits_2(tmp_path: Path) -> None:
    empty = init_db(f"sqlite:///{tmp_path / 'empty.sqlite'}")
    res = invoke("claims", "--db", empty, "--out", str(tmp_path))
    assert res.exit_code == 1 and "nothing to draw:" in res.output
    assert "missing: individual-losses: no runs in the store (20 claims, figure5)" in res.output
    assert "holds no runs of the claims' studies; run roboaux study run individual-losses\n" in res.output
    assert not (tmp_path / "claims.md").exists()
    res = invoke("claims", "--db", empty, "--reps", "5")
    assert res.exit_code == 2 and "need --last >= 1 and --reps >= 100, got 10 and 5" in res.output
    assert "Traceback" not in res.output
