"""The store's tables as SQLAlchemy 2.x typed models.

Jobs are identified by the SHA-256 of their canonical config; a study is a set of (job, arm) links;
each try at running a job is an attempt; per-epoch metrics are long and narrow, one value per row.
The schema is created and changed only by the Alembic revisions in ``migrations/versions``; a test
checks that they and these models agree. ``SCHEMA_VERSION`` is the newest revision.
"""

from __future__ import annotations

import datetime as dt
import math
from typing import Any, ClassVar

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    DateTime,
    Dialect,
    Double,
    Enum,
    ForeignKey,
    Index,
    MetaData,
    SmallInteger,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

SCHEMA_VERSION = "0003"
"""Alembic head revision; revisions are zero-padded integers so versions compare as numbers."""

STATES = (
    "pending",
    "running",
    "succeeded",
    "failed",
    "diverged",
    "lost",
    "interrupted",
    "cancelled",
    "pruned",
)
FINISHED_STATES = frozenset(STATES) - {"pending", "running"}

# Metric encoding (Optuna's TrialIntermediateValueType, plus -0.0): SQLite stores NaN as NULL and
# -0.0 as 0, so the type column is the truth; ``value`` keeps +-inf natively so plain SQL sees them.
FINITE, NAN, POS_INF, NEG_INF, NEG_ZERO = 0, 1, 2, 3, 4


def encode_float(v: float) -> tuple[float | None, int]:
    """Split a float into (stored value, value type) so that :func:`decode_float` restores it."""
    v = float(v)
    if math.isnan(v):
        return None, NAN
    if math.isinf(v):
        return v, POS_INF if v > 0 else NEG_INF
    if v == 0.0 and math.copysign(1.0, v) < 0:
        return 0.0, NEG_ZERO
    return v, FINITE


def decode_float(stored: float | None, value_type: int) -> float:
    """The exact float that :func:`encode_float` split."""
    if value_type == NAN:
        return math.nan
    if value_type == POS_INF:
        return math.inf
    if value_type == NEG_INF:
        return -math.inf
    if value_type == NEG_ZERO:
        return -0.0
    return float(stored)  # type: ignore[arg-type]


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Timezone-aware UTC in Python on every backend (SQLite keeps naive text)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: the store keeps UTC only")
        value = value.astimezone(dt.UTC)
        # SQLite compares datetimes as text: store one naive UTC format.
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value.astimezone(dt.UTC)


NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {dt.datetime: UTCDateTime, str: Text}

    def __repr__(self) -> str:
        pk = ", ".join(f"{c.name}={getattr(self, c.key)!r}" for c in self.__table__.primary_key)
        return f"{type(self).__name__}({pk})"


class Study(Base):
    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    spec_json: Mapped[str | None]
    created_at: Mapped[dt.datetime]
    updated_at: Mapped[dt.datetime]


class Job(Base):
    __tablename__ = "jobs"

    hash: Mapped[str] = mapped_column(String(64), primary_key=True)
    """SHA-256 of config_json (RunConfig.config_hash)."""
    pack_key: Mapped[str] = mapped_column(String(64), index=True)
    """Hash of the config without its seed: jobs with equal pack keys can train as one pack."""
    env_id: Mapped[str] = mapped_column(String(100))
    seed: Mapped[int]
    budget: Mapped[str] = mapped_column(String(32))
    profile: Mapped[str] = mapped_column(String(32))
    epochs: Mapped[int]
    config_json: Mapped[str]
    created_at: Mapped[dt.datetime]
    stop_requested_at: Mapped[dt.datetime | None]
    """Set by RunStore.request_stop (a sweep's pruner): the job stops at its next epoch boundary
    and is not claimed again until RunStore.clear_stop."""


class StudyJob(Base):
    """A job's membership in a study arm; ``position`` is the study's deterministic run order."""

    __tablename__ = "study_jobs"

    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id", ondelete="CASCADE"), primary_key=True)
    job_hash: Mapped[str] = mapped_column(ForeignKey("jobs.hash"), primary_key=True, index=True)
    arm: Mapped[str] = mapped_column(String(200), primary_key=True)
    """"" when the job was added without an arm (primary-key columns cannot be NULL)."""
    position: Mapped[int]


class Attempt(Base):
    """One try at running a job; ``attempt_no`` counts 1, 2, ... per job, the highest is the latest."""

    __tablename__ = "attempts"
    __table_args__ = (
        UniqueConstraint("job_hash", "attempt_no"),
        Index(None, "state", "heartbeat_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    job_hash: Mapped[str] = mapped_column(ForeignKey("jobs.hash"))
    attempt_no: Mapped[int]
    state: Mapped[str] = mapped_column(
        Enum(*STATES, name="state", native_enum=False, create_constraint=True, length=16)
    )
    previous_attempt_id: Mapped[int | None] = mapped_column(ForeignKey("attempts.id"))
    resumed_from_epoch: Mapped[int | None]
    """Epochs <= this were copied from the previous attempt when this one was claimed."""
    worker: Mapped[str | None] = mapped_column(String(200))
    host: Mapped[str | None] = mapped_column(String(255))
    pid: Mapped[int | None]
    created_at: Mapped[dt.datetime]
    started_at: Mapped[dt.datetime | None]
    heartbeat_at: Mapped[dt.datetime | None]
    ended_at: Mapped[dt.datetime | None]
    error: Mapped[str | None]
    traceback: Mapped[str | None]
    git_commit: Mapped[str | None] = mapped_column(String(40))
    git_dirty: Mapped[bool | None]
    python_version: Mapped[str | None] = mapped_column(String(64))
    torch_version: Mapped[str | None] = mapped_column(String(64))
    gymnasium_version: Mapped[str | None] = mapped_column(String(64))
    mujoco_version: Mapped[str | None] = mapped_column(String(64))
    roboaux_version: Mapped[str | None] = mapped_column(String(64))
    command: Mapped[str | None]
    lease_token: Mapped[str | None] = mapped_column(String(32))
    """A fresh random token per claim: the runner's writes of the attempt must present it."""


class MetricKey(Base):
    """Metric names, stored once: the metrics table holds millions of rows."""

    __tablename__ = "metric_keys"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)


class Metric(Base):
    """One value of one key after one epoch of one attempt; a replayed epoch overwrites (upsert)."""

    __tablename__ = "metrics"
    __table_args__ = (
        CheckConstraint("value_type BETWEEN 0 AND 4", name="value_type"),
        {"sqlite_with_rowid": False},  # the primary key is the table: half the file size
    )

    attempt_id: Mapped[int] = mapped_column(
        ForeignKey("attempts.id", ondelete="CASCADE"), primary_key=True, autoincrement=False
    )
    epoch: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    key_id: Mapped[int] = mapped_column(ForeignKey("metric_keys.id"), primary_key=True, autoincrement=False)
    value: Mapped[float | None] = mapped_column(Double)
    value_type: Mapped[int] = mapped_column(SmallInteger)


class Episode(Base):
    """A raw evaluation (or training) episode, kept so a "final score" can be redefined later."""

    __tablename__ = "episodes"
    __table_args__ = (
        CheckConstraint("return_type BETWEEN 0 AND 4", name="return_type"),
        {"sqlite_with_rowid": False},
    )

    attempt_id: Mapped[int] = mapped_column(
        ForeignKey("attempts.id", ondelete="CASCADE"), primary_key=True, autoincrement=False
    )
    epoch: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    kind: Mapped[str] = mapped_column(String(32), primary_key=True)
    episode: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    episode_return: Mapped[float | None] = mapped_column(Double)
    return_type: Mapped[int] = mapped_column(SmallInteger)
    length: Mapped[int]


class Artifact(Base):
    __tablename__ = "artifacts"

    id: Mapped[int] = mapped_column(primary_key=True)
    attempt_id: Mapped[int] = mapped_column(ForeignKey("attempts.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(32))
    path: Mapped[str]
    epoch: Mapped[int | None]
    size_bytes: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime]
