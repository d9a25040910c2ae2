"""``roboaux worker``: its options, and bad input as one line with exit code 2 before anything is
claimed (an unreachable database, a wrong URL scheme, a runs folder it cannot write, a store of a
newer schema, a missing store or study, inconsistent options)."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import create_engine
from store_helpers import make_cfg
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.db import RunStore

WIDE = {"COLUMNS": "200"}


def _worker(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["worker", *args], env=WIDE)
    return result.exit_code, result.output


def test_help_lists_every_option() -> None:
    code, out = _worker("--help")
    assert code == 0
    for option in ("--db", "--runs-dir", "--max-jobs", "--idle-exit", "--stop-after", "--study", "--label",
                   "--workers-label", "--host", "--workers", "--pack", "--lease", "--heartbeat"):  # fmt: skip
        assert option in out, option


@pytest.fixture
def submitted(sqlite_url: str) -> str:
    """A store holding one runnable job of study "s"."""
    with RunStore(sqlite_url) as store:
        store.add_job(make_cfg(), "s")
    return sqlite_url


def _nothing_claimed(url: str) -> None:
    with RunStore(url) as store:
        assert store.runnable_jobs("s") and all(not store.attempts(h) for h in store.runnable_jobs("s"))


def test_bad_input_is_one_line_exit_2_and_nothing_claimed(submitted: str, tmp_path: Path) -> None:
    not_a_dir = tmp_path / "notes.txt"
    not_a_dir.write_text("a file, not a folder\n")
    runs = ["--runs-dir", str(tmp_path / "runs")]
    cases = [
        (["--db", "postgresql+psycopg://nobody@127.0.0.1:1/x", *runs], "cannot reach postgresql+psycopg://"),
        (["--db", "mysql://u@localhost/x", *runs], "unsupported database 'mysql'"),
        (["--db", "http://example.com/store", *runs], "unsupported database 'http'"),
        (["--db", submitted, "--runs-dir", str(not_a_dir / "r")], f"{not_a_dir / 'r'} is not writable"),
        (["--db", str(tmp_path / "missing.sqlite"), *runs], "no database at"),
        (["--db", submitted, "--study", "nope", *runs], "no study 'nope'"),
        (["--db", submitted, "--lease", "2", "--heartbeat", "1", *runs], "more than twice --heartbeat"),
        (["--db", submitted, "--max-jobs", "0", *runs], "--max-jobs must be positive"),
    ]  # fmt: skip
    for args, says in cases:
        code, out = _worker(*args)
        assert code == 2, (args, out)
        assert len(out.strip().splitlines()) == 1 and says in out, (args, out)
        assert "Traceback" not in out
    assert not (tmp_path / "missing.sqlite").exists()
    _nothing_claimed(submitted)


def test_a_store_of_a_newer_schema_is_refused_untouched(submitted: str, tmp_path: Path) -> None:
    engine = create_engine(submitted)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0099'")
    engine.dispose()
    code, out = _worker("--db", submitted, "--runs-dir", str(tmp_path / "runs"))
    assert code == 2 and len(out.strip().splitlines()) == 1, out
    assert "schema version 0099, newer than this roboaux-lab's" in out
    engine = create_engine(submitted)
    with engine.begin() as conn:
        assert conn.exec_driver_sql("SELECT count(*) FROM attempts").scalar() == 0
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0003'")
    engine.dispose()
    _nothing_claimed(submitted)
