"""``roboaux report profiles STUDY`` and ``--profile`` on the figures, through Typer's CliRunner."""

from __future__ import annotations

from pathlib import Path

import pytest
from profile_helpers import build_profiles
from typer.testing import CliRunner

from roboaux_lab.commands.report import report_app

runner = CliRunner()


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_profiles(f"sqlite:///{tmp_path_factory.mktemp('cli-profiles') / 'store.sqlite'}")


def invoke(*args: str):
    return runner.invoke(report_app, list(args), catch_exceptions=False, env={"COLUMNS": "250"})


def test_profiles_writes_the_overlay_and_lists_what_is_missing(url: str, tmp_path: Path) -> None:
    res = invoke("profiles", "individual-losses", "--db", url, "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    png = tmp_path / "profiles-individual-losses.png"
    assert png.read_bytes()[:4] == b"\x89PNG" and f"wrote {png}" in res.output
    assert (
        "missing: profiles Humanoid-v5 / tc (code): no runs; run roboaux study run individual-losses "
        "--budget smoke --profile code --env Humanoid-v5" in res.output
    )
    res = invoke("profiles", "individual-losses", "--budget", "full", "--db", url, "--out", str(tmp_path))
    assert res.exit_code == 0, res.output
    assert "no thesis runs of individual-losses at budget full" in res.output


def test_profiles_with_nothing_to_draw_or_bad_input(url: str, tmp_path: Path) -> None:
    res = invoke("profiles", "joint-losses", "--db", url, "--out", str(tmp_path))
    assert res.exit_code == 1 and "nothing to draw:" in res.output
    assert "roboaux study run joint-losses --profile code" in res.output
    res = invoke("profiles", "individual-losses", "--budget", "huge", "--db", url, "--out", str(tmp_path))
    assert res.exit_code == 2 and "unknown budget 'huge'; valid: full, quick, smoke" in res.output
    assert not list(tmp_path.iterdir())


def test_figures_take_a_profile(url: str, tmp_path: Path) -> None:
    args = ["--study", "individual-losses@smoke", "--db", url, "--out", str(tmp_path)]
    res = invoke("figure5", *args, "--profile", "code")
    assert res.exit_code == 0, res.output
    assert "figure5 Humanoid-v5 / tc: no runs; run roboaux study run individual-losses --budget smoke " \
        "--profile code --env Humanoid-v5" in res.output  # fmt: skip
    res = invoke("stats", *args, "--profile", "code", "--reps", "200")
    assert res.exit_code == 0, res.output
    res = invoke("figure6", "--db", url, "--out", str(tmp_path), "--profile", "code")
    assert res.exit_code == 1
    assert "no runs of study 'joint-losses' under profile code" in res.output
    assert "run roboaux study run joint-losses --profile code" in res.output


def test_the_report_group_lists_profiles() -> None:
    res = invoke("--help")
    assert res.exit_code == 0 and "profiles" in res.output
    res = invoke("figure5", "--help")
    assert "--profile" in res.output
