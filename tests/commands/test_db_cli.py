"""`roboaux db info|export|migrate` through Typer's CliRunner on the sub-app."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import create_engine
from store_helpers import make_cfg
from typer.testing import CliRunner

from roboaux_lab.commands.db import db_app
from roboaux_lab.db import SCHEMA_VERSION, RunStore
from roboaux_lab.db.export import TABLES

runner = CliRunner()


@pytest.fixture
def filled(sqlite_url: str) -> str:
    with RunStore(sqlite_url) as store:
        store.add_jobs([make_cfg(0), make_cfg(1)], "grid", ["a", "a"])
        (job,) = store.claim_next("grid", "w0", os.getpid(), "h")
        store.log_epoch(job.attempt_id, 1, {"rollout/return_history": 1.5, "x": math.nan})
        store.log_epoch(job.attempt_id, 2, {"rollout/return_history": math.inf, "x": -0.0})
        store.finish_attempt(job.attempt_id, "succeeded")
    return sqlite_url


def test_info_shows_path_schema_and_counts(filled: str) -> None:
    res = runner.invoke(db_app, ["info", "--db", filled])
    assert res.exit_code == 0, res.output
    assert filled.removeprefix("sqlite:///") in res.stdout
    assert f"schema   {SCHEMA_VERSION}" in res.stdout
    assert "1 studies, 2 jobs, 1 attempts, 4 metric rows" in res.stdout
    assert "attempts succeeded 1" in res.stdout
    assert "grid" in res.stdout and "pending" in res.stdout


def test_info_reads_the_environment_variable(filled: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROBOAUX_DB", filled)
    res = runner.invoke(db_app, ["info"])
    assert res.exit_code == 0 and filled.removeprefix("sqlite:///") in res.stdout


def test_info_on_missing_file_fails_cleanly_and_creates_nothing(tmp_path: Path) -> None:
    path = tmp_path / "db" / "missing.sqlite"
    res = runner.invoke(db_app, ["info", "--db", str(path)])
    assert res.exit_code == 1
    assert res.stderr.strip() == f"error: no database at {path} (a study run creates it)"
    assert "Traceback" not in res.output and not path.parent.exists()


def test_info_on_newer_schema_fails_cleanly(filled: str) -> None:
    engine = create_engine(filled)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0042'")
    engine.dispose()
    res = runner.invoke(db_app, ["info", "--db", filled])
    assert res.exit_code == 1 and res.stderr.startswith("error: ")
    assert "0042" in res.stderr and "newer" in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_writes_tables_and_tidy_frames(filled: str, tmp_path: Path, fmt: str) -> None:
    out = tmp_path / "export"
    res = runner.invoke(db_app, ["export", "--db", filled, "--format", fmt, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.{fmt}" for n in [*TABLES, "curves", "runs"])
    read = pd.read_csv if fmt == "csv" else pd.read_parquet
    df = read(out / f"curves.{fmt}").set_index(["epoch", "key"])["value"]
    assert df[(1, "rollout/return_history")] == 1.5 and df[(2, "rollout/return_history")] == math.inf
    assert math.isnan(df[(1, "x")])
    assert len(read(out / f"metrics.{fmt}")) == 4
    assert read(out / f"runs.{fmt}")["state"].tolist() == ["succeeded", "pending"]
    assert len(read(out / f"artifacts.{fmt}")) == 0  # empty tables still get a file


def test_export_unknown_format_fails_cleanly(filled: str, tmp_path: Path) -> None:
    res = runner.invoke(db_app, ["export", "--db", filled, "--format", "xlsx", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert res.stderr.strip() == "error: unknown export format 'xlsx'; valid: csv, parquet"
    assert not (tmp_path / "o").exists()


def test_migrate_creates_a_store(tmp_path: Path) -> None:
    path = tmp_path / "new.sqlite"
    res = runner.invoke(db_app, ["migrate", "--db", str(path)])
    assert res.exit_code == 0 and path.is_file()
    assert runner.invoke(db_app, ["info", "--db", str(path)]).exit_code == 0


def test_info_on_older_schema_says_how_to_migrate(tmp_path: Path) -> None:
    from alembic import command

    from roboaux_lab.db.engine import alembic_config, make_engine

    url = f"sqlite:///{tmp_path / 'old.sqlite'}"
    engine = make_engine(url, create=True)
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), "0001")
    engine.dispose()
    res = runner.invoke(db_app, ["info", "--db", url])
    assert res.exit_code == 0 and "schema   0001" in res.stdout and "roboaux db migrate" in res.stdout
    assert runner.invoke(db_app, ["migrate", "--db", url]).exit_code == 0
    assert f"schema   {SCHEMA_VERSION}" in runner.invoke(db_app, ["info", "--db", url]).stdout


def test_copy_prints_one_summary_line_and_the_copy_reads_the_same(filled: str, tmp_path: Path) -> None:
    target = tmp_path / "moved" / "copy.sqlite"
    res = runner.invoke(db_app, ["copy", "--from", filled, "--to", str(target)])
    assert res.exit_code == 0, res.output
    source = filled.removeprefix("sqlite:///")
    assert res.stdout.splitlines() == [
        "copied 1 studies, 2 jobs, 1 attempts, 4 metric rows, 0 episodes, 0 artifacts "
        f"from {source} to {target}"
    ]
    info = runner.invoke(db_app, ["info", "--db", str(target)])
    assert "1 studies, 2 jobs, 1 attempts, 4 metric rows" in info.stdout


def test_copy_into_a_non_empty_target_needs_merge(filled: str, tmp_path: Path) -> None:
    target = tmp_path / "t.sqlite"
    assert runner.invoke(db_app, ["copy", "--from", filled, "--to", str(target)]).exit_code == 0
    before = target.read_bytes()
    res = runner.invoke(db_app, ["copy", "--from", filled, "--to", str(target)])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert res.stderr.strip() == (
        f"error: target {target} is not empty (1 studies, 2 jobs, 1 attempts, 2 metric_keys): "
        "copy into a new database, or merge into it"
    )
    assert target.read_bytes() == before
    res = runner.invoke(db_app, ["copy", "--from", filled, "--to", str(target), "--merge"])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith("copied 0 studies, 0 jobs, 0 attempts, 0 metric rows")
    assert "merged into 1 studies and 2 jobs already there, skipped 1 attempts" in res.stdout


def _newer(url: str) -> str:
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0042'")
    engine.dispose()
    return url


@pytest.mark.parametrize(
    ("source", "says"),
    [
        ("mysql://u@localhost/db", "unsupported database 'mysql'"),
        ("postgresql+psycopg://u@127.0.0.1:1/db", "cannot reach postgresql+psycopg://u@127.0.0.1:1/db"),
        ("MISSING", "no database at"),
        ("NEWER", "schema version 0042, newer than this roboaux-lab's"),
    ],
)
def test_copy_bad_input_is_one_line_and_writes_nothing(
    filled: str, tmp_path: Path, source: str, says: str
) -> None:
    source = {"MISSING": str(tmp_path / "none.sqlite"), "NEWER": _newer(filled)}.get(source, source)
    target = tmp_path / "target" / "t.sqlite"
    res = runner.invoke(db_app, ["copy", "--from", source, "--to", str(target)])
    assert res.exit_code == 1 and "Traceback" not in res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], res.stderr
    assert not target.parent.exists()


def test_copy_to_an_unreachable_target_writes_nothing(filled: str) -> None:
    res = runner.invoke(db_app, ["copy", "--from", filled, "--to", "postgresql+psycopg://u@127.0.0.1:1/db"])
    assert res.exit_code == 1 and res.stderr.startswith(
        "error: cannot reach postgresql+psycopg://u@127.0.0.1:1/db"
    )


def test_copy_progress_draws_bars_for_big_tables_on_a_terminal_only() -> None:
    import io

    from rich.console import Console

    from roboaux_lab.commands.db import CopyProgress

    out = io.StringIO()
    with CopyProgress(Console(file=out, force_terminal=True), min_rows=100) as bars:
        bars("studies", 3, 3)
        bars("metrics", 50, 200)
        bars("metrics", 200, 200)
        assert list(bars.tasks) == ["metrics"] and bars.progress.tasks[0].completed == 200
    assert not bars.progress.live.is_started
    with CopyProgress(Console(file=io.StringIO(), force_terminal=False), min_rows=100) as quiet:
        quiet("metrics", 50, 200)
    assert quiet.tasks == {}
