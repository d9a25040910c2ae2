"""Optuna's storage beside the run store: a journal file next to SQLite, a schema ``optuna`` in a
PostgreSQL store (never Optuna's tables in ours), and a clear line for anything else."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import optuna
import pg_server
import pytest
from sqlalchemy import create_engine, inspect
from tune_helpers import curve, sweep

from roboaux_lab.db import init_db
from roboaux_lab.db.models import Base
from roboaux_lab.tune import FakeExecutor, TuneError, Tuner, dashboard_target, journal_path, optuna_storage


def test_the_journal_goes_beside_a_sqlite_store(tmp_path: Path) -> None:
    assert journal_path(str(tmp_path / "db" / "roboaux.sqlite")) == tmp_path / "db" / "roboaux.optuna.journal"
    assert dashboard_target(f"sqlite:///{tmp_path}/x.db") == str(tmp_path / "x.optuna.journal")
    with pytest.raises(
        TuneError,
        match=r"in-memory SQLite cannot be shared .*; Optuna.s journal goes beside the store.s file",
    ):
        optuna_storage("sqlite://")
    with pytest.raises(TuneError, match="Optuna's storage goes beside SQLite or PostgreSQL stores only"):
        optuna_storage("mysql+pymysql://u@localhost/db")


@pytest.fixture(scope="module")
def pg_url() -> Iterator[str]:
    yield from pg_server.serve()


def test_on_postgresql_optunas_tables_live_in_their_own_schema(tmp_path: Path, pg_url: str) -> None:
    url = init_db(pg_url)
    spec = sweep(tmp_path, trials=2)
    study = Tuner(spec, url, FakeExecutor(url, curve)).run()
    assert len(study.get_trials()) == 2
    engine = create_engine(url)
    try:
        names = inspect(engine)
        ours = set(Base.metadata.tables) | {"alembic_version"}
        assert set(names.get_table_names(schema="public")) <= ours  # nothing of Optuna's in ours
        assert {"studies", "trials", "trial_params", "trial_values"} <= set(
            names.get_table_names(schema="optuna")
        )
    finally:
        engine.dispose()
    again = optuna.load_study(study_name="s", storage=optuna_storage(url))
    assert [t.value for t in again.get_trials()] == [t.value for t in study.get_trials()]
    assert dashboard_target(url).endswith("?options=-csearch_path%3Doptuna")
