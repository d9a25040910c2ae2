"""Fixtures of the report tests: one known store per session (building it takes well under 1 s)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest
from report_helpers import build

matplotlib.use("Agg")


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)


@pytest.fixture(scope="session")
def store_url(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("reports") / "store.sqlite"
    return build(f"sqlite:///{path}")


@pytest.fixture
def empty_url(tmp_path: Path) -> str:
    from roboaux_lab.db import init_db

    url = f"sqlite:///{tmp_path / 'empty.sqlite'}"
    init_db(url)
    return url
