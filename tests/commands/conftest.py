"""Fixtures of the command tests: the parts' test helpers (study files, known stores) and a clean env.

The helpers stay beside the parts they build data for (tests/studies, tests/db, tests/reports);
this folder only puts them on sys.path, as tests/runner does for study_helpers.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib
import pytest

_TESTS = Path(__file__).resolve().parents[1]
for _part in ("studies", "db", "reports"):
    if str(_TESTS / _part) not in sys.path:
        sys.path.insert(0, str(_TESTS / _part))

from report_helpers import build  # noqa: E402

matplotlib.use("Agg")


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    """An initialised, empty SQLite store."""
    from roboaux_lab.db import init_db

    return init_db(f"sqlite:///{tmp_path / 'store.sqlite'}")


@pytest.fixture
def empty_url(sqlite_url: str) -> str:
    return sqlite_url


@pytest.fixture(scope="session")
def store_url(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The report tests' known store (report_helpers.build), built once per session."""
    path = tmp_path_factory.mktemp("reports") / "store.sqlite"
    return build(f"sqlite:///{path}")
