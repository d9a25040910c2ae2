"""The root app: the entry point pyproject names, and the commands it lists."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from roboaux_lab.commands.app import app


def test_the_entry_point_is_the_command_layers_app() -> None:
    import roboaux_lab.cli

    assert roboaux_lab.cli.app is app


def test_help_lists_train_then_the_groups() -> None:
    res = CliRunner().invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    rows = [line.split()[1] for line in res.output.splitlines() if line.startswith("│ ") and "  " in line]
    assert [r for r in rows if r in ("train", "study", "db", "report")] == ["train", "study", "db", "report"]


def test_python_dash_m_runs_the_same_app() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "roboaux_lab", "study", "--help"], capture_output=True, text=True, check=True
    )
    assert "Usage: roboaux study" in done.stdout and "plan" in done.stdout


def test_version_alone_prints_the_version() -> None:
    from roboaux_lab import __version__

    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == __version__
