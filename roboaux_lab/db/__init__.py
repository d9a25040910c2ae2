"""The run store: every run, attempt and per-epoch metric in SQLite (or PostgreSQL), read from pandas.

Writers use :class:`RunStore`; readers use :func:`curves`, :func:`runs`, :func:`final_scores` and
:func:`episodes` (pandas, loaded on first use), or the SQL views ``curves`` and ``runs``. See
docs/store.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from roboaux_lab.db.control import StudyJobRecord
from roboaux_lab.db.engine import DEFAULT_URL, ENV_VAR, check_url, init_db, resolve_url
from roboaux_lab.db.errors import (
    AttemptStateError,
    LeaseLostError,
    NotADatabaseError,
    SchemaError,
    StoreError,
    StoreNotFoundError,
    UnreachableError,
)
from roboaux_lab.db.models import SCHEMA_VERSION, STATES
from roboaux_lab.db.provenance import Provenance, collect_provenance
from roboaux_lab.db.records import (
    ArtifactRecord,
    AttemptError,
    AttemptRecord,
    ClaimedJob,
    JobRecord,
    RunningAttempt,
    StudyRecord,
    StudyStatus,
)
from roboaux_lab.db.store import RunStore

if TYPE_CHECKING:
    from roboaux_lab.db.frames import curves, episodes, final_scores, runs

_FRAMES = ("curves", "runs", "final_scores", "episodes")


def __getattr__(name: str) -> Any:
    # pandas costs ~0.5 s to import; workers that only write never pay it.
    if name in _FRAMES:
        from roboaux_lab.db import frames

        return getattr(frames, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_URL",
    "ENV_VAR",
    "SCHEMA_VERSION",
    "STATES",
    "ArtifactRecord",
    "AttemptError",
    "AttemptRecord",
    "AttemptStateError",
    "ClaimedJob",
    "JobRecord",
    "LeaseLostError",
    "NotADatabaseError",
    "Provenance",
    "RunStore",
    "RunningAttempt",
    "SchemaError",
    "StoreError",
    "StoreNotFoundError",
    "StudyJobRecord",
    "StudyRecord",
    "StudyStatus",
    "UnreachableError",
    "check_url",
    "collect_provenance",
    "curves",
    "episodes",
    "final_scores",
    "init_db",
    "resolve_url",
    "runs",
]
