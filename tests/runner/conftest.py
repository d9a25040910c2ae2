"""The runner tests share the study-file helpers of tests/studies (study_helpers)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

_STUDIES = str(Path(__file__).resolve().parents[1] / "studies")
if _STUDIES not in sys.path:
    sys.path.insert(0, _STUDIES)


@pytest.fixture(autouse=True)
def _no_env_db(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROBOAUX_DB", raising=False)
