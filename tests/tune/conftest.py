"""The tuner tests: sweeps on tiny Pendulum configs, run by the fake executor into a real store.

They share the sweep-file helpers of tests/studies and the PostgreSQL server of tests/db."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

_TESTS = Path(__file__).resolve().parents[1]
for _part in ("studies", "db"):  # sweep_helpers, study_helpers; pg_server
    if str(_TESTS / _part) not in sys.path:
        sys.path.insert(0, str(_TESTS / _part))


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)


@pytest.fixture(autouse=True)
def _quiet_optuna() -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)


@pytest.fixture
def url(tmp_path: Path) -> str:
    """An initialised, empty SQLite store (Optuna's journal goes beside it)."""
    from roboaux_lab.db import init_db

    return init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")
