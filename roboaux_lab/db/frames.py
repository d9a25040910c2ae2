"""The pandas API: tidy, unsampled frames straight from the store, read-only.

Every function takes ``db``: a SQLAlchemy URL, a SQLite path, or None (``$ROBOAUX_DB``, then
``sqlite:///db/roboaux.sqlite``). Each call opens a read-only connection (SQLite ``mode=ro``), reads
in one snapshot, and closes it, so it is safe while a study is running.

A job's data come from its *latest* attempt among ``states`` (default: the latest succeeded one).
Because a resumed attempt starts with a copy of its predecessor's epochs, that one attempt holds the
whole curve. A job linked to several studies or arms appears once per (study, arm); a job in no
study has study and arm missing (only when ``study`` is None).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeAlias

import numpy as np
import pandas as pd
from sqlalchemy import Connection, Select, Subquery, and_, func, select

from roboaux_lab.config import RunConfig
from roboaux_lab.db.engine import check_schema, display_name, make_engine, resolve_url
from roboaux_lab.db.models import (
    NAN,
    NEG_INF,
    NEG_ZERO,
    POS_INF,
    STATES,
    Attempt,
    Episode,
    Job,
    Metric,
    MetricKey,
    Study,
    StudyJob,
)

AnySelect: TypeAlias = "Select[*tuple[Any, ...]]"

CURVE_COLUMNS = ["study", "arm", "env", "seed", "job", "epoch", "key", "value"]
EPISODE_COLUMNS = ["study", "arm", "env", "seed", "job", "epoch", "kind", "episode", "return", "length"]
SCORE_COLUMNS = ["study", "arm", "env", "seed", "job", "score", "epochs", "last_epoch"]
RUN_COLUMNS = ["study", "arm", "job", "env", "seed", "budget", "profile", "epochs", "state", "attempts",
               "attempt", "last_epoch", "started_at", "ended_at", "error"]  # fmt: skip


@contextmanager
def _connect(db: str | None) -> Iterator[Connection]:
    url = resolve_url(db)
    engine = make_engine(url, readonly=True)
    try:
        with engine.connect() as conn:
            check_schema(conn, display_name(url))
            yield conn
    finally:
        engine.dispose()


def _check_states(states: Sequence[str]) -> list[str]:
    if isinstance(states, str):
        states = [states]
    bad = [s for s in states if s not in STATES]
    if bad or not states:
        raise ValueError(f"unknown attempt states {bad or states}; valid: {', '.join(STATES)}")
    return list(states)


def _latest(states: Sequence[str]) -> Subquery:
    """Each job's latest attempt among ``states``: (id, job_hash, state)."""
    a = Attempt.__table__
    n = (
        select(a.c.job_hash, func.max(a.c.attempt_no).label("attempt_no"))
        .where(a.c.state.in_(_check_states(states)))
        .group_by(a.c.job_hash)
        .subquery("n")
    )
    on = and_(a.c.job_hash == n.c.job_hash, a.c.attempt_no == n.c.attempt_no)
    return select(a.c.id, a.c.job_hash, a.c.state).join(n, on).subquery("la")


def _in_study(q: AnySelect, study: str | None) -> AnySelect:
    q = q.outerjoin(StudyJob, StudyJob.job_hash == Job.hash).outerjoin(Study, Study.id == StudyJob.study_id)
    return q.where(Study.name == study) if study is not None else q


def _membership() -> list[Any]:
    return [Study.name.label("study"), StudyJob.arm.label("arm"), Job.env_id.label("env"),
            Job.seed.label("seed"), Job.hash.label("job")]  # fmt: skip


def _decode(stored: pd.Series, vtype: pd.Series) -> np.ndarray:
    t = vtype.to_numpy()
    conds = [t == NAN, t == POS_INF, t == NEG_INF, t == NEG_ZERO]
    return np.select(conds, [np.nan, np.inf, -np.inf, -0.0], stored.to_numpy(dtype=float, na_value=np.nan))


def _read(q: AnySelect, conn: Connection, sort: list[str]) -> pd.DataFrame:
    df = pd.read_sql(q, conn)
    return df.sort_values(sort, na_position="last", kind="stable", ignore_index=True) if len(df) else df


def curves(
    study: str | None = None,
    keys: Sequence[str] | None = None,
    db: str | None = None,
    *,
    states: Sequence[str] = ("succeeded",),
    with_attempt: bool = False,
) -> pd.DataFrame:
    """Per-epoch metrics as one long frame, every stored epoch (never sampled).

    Args:
        study: Only this study's jobs; None for all.
        keys: Only these metric keys (e.g. ``["rollout/return_history", "aux/critic/caus"]``).
        db: Database URL or path; None for the default.
        states: Attempt states to read from, e.g. ``("succeeded", "running", "diverged")``.
        with_attempt: Add columns ``attempt`` (id) and ``state``.

    Returns:
        Columns study, arm, env, seed, job, epoch, key, value; values exact (NaN, +-inf), sorted by
        study, arm, job, key, epoch.
    """
    la = _latest(states)
    extra = [la.c.id.label("attempt"), la.c.state.label("state")] if with_attempt else []
    q: AnySelect = (
        select(
            *_membership(), Metric.epoch, MetricKey.name.label("key"), Metric.value, Metric.value_type, *extra
        )
        .select_from(la)
        .join(Job, Job.hash == la.c.job_hash)
        .join(Metric, Metric.attempt_id == la.c.id)
        .join(MetricKey, MetricKey.id == Metric.key_id)
    )
    q = _in_study(q, study)
    if keys is not None:
        q = q.where(MetricKey.name.in_(list(keys)))
    with _connect(db) as conn:
        df = _read(q, conn, ["study", "arm", "env", "seed", "job", "key", "epoch"])
    df["value"] = _decode(df["value"], df.pop("value_type")) if len(df) else df["value"].astype(float)
    columns = CURVE_COLUMNS + (["attempt", "state"] if with_attempt else [])
    return df.astype({"seed": "int64", "epoch": "int64", "value": "float64"})[columns]


def episodes(
    study: str | None = None,
    kind: str | None = None,
    db: str | None = None,
    *,
    states: Sequence[str] = ("succeeded",),
) -> pd.DataFrame:
    """Raw episodes (returns and lengths) per job and epoch.

    Args:
        study: Only this study's jobs; None for all.
        kind: Only this kind (e.g. "eval"); None for all.
        db: Database URL or path; None for the default.
        states: Attempt states to read from.

    Returns:
        Columns study, arm, env, seed, job, epoch, kind, episode, return, length.
    """
    la = _latest(states)
    q = (
        select(
            *_membership(),
            Episode.epoch,
            Episode.kind,
            Episode.episode,
            Episode.episode_return,
            Episode.return_type,
            Episode.length,
        )
        .select_from(la)
        .join(Job, Job.hash == la.c.job_hash)
        .join(Episode, Episode.attempt_id == la.c.id)
    )
    q = _in_study(q, study)
    if kind is not None:
        q = q.where(Episode.kind == kind)
    with _connect(db) as conn:
        df = _read(q, conn, ["study", "arm", "env", "seed", "job", "kind", "epoch", "episode"])
    ret = df.pop("episode_return")
    df["return"] = _decode(ret, df.pop("return_type")) if len(df) else ret.astype(float)
    types = {"seed": "int64", "epoch": "int64", "episode": "int64", "return": "float64", "length": "int64"}
    return df.astype(types)[EPISODE_COLUMNS]


def final_scores(
    study: str | None = None,
    key: str = "rollout/return_history",
    last: int = 10,
    db: str | None = None,
    *,
    states: Sequence[str] = ("succeeded",),
) -> pd.DataFrame:
    """The mean of ``key`` over each job's last ``last`` stored epochs.

    A NaN among those epochs makes the score NaN (a diverged run is not silently averaged), except
    the NaNs before the key first held a number: ``rollout/return_history`` is NaN until the first
    episode ends, which says nothing about the run.

    Returns:
        Columns study, arm, env, seed, job, score, epochs (how many were averaged), last_epoch.
    """
    if last < 1:
        raise ValueError(f"last must be >= 1, got {last}")
    df = curves(study, [key], db, states=states)
    if df.empty:
        return pd.DataFrame({c: pd.Series(dtype=float if c == "score" else object) for c in SCORE_COLUMNS})
    ids = ["study", "arm", "env", "seed", "job"]
    df = df.sort_values([*ids, "epoch"], na_position="last")
    started = df["value"].notna().astype(int).groupby([df[c] for c in ids], dropna=False).cummax()
    df = df[started.astype(bool)]
    if df.empty:
        return pd.DataFrame({c: pd.Series(dtype=float if c == "score" else object) for c in SCORE_COLUMNS})
    tail = df.groupby(ids, dropna=False).tail(last)
    g = tail.groupby(ids, dropna=False, sort=True)
    out = g.agg(
        score=("value", lambda v: float(np.mean(v.to_numpy()))),
        epochs=("epoch", "size"),
        last_epoch=("epoch", "max"),
    )
    return out.reset_index()[SCORE_COLUMNS]


def runs(
    study: str | None = None, db: str | None = None, *, states: Sequence[str] | None = None
) -> pd.DataFrame:
    """One row per job (per study and arm it belongs to), with its config flattened to columns.

    Args:
        study: Only this study's jobs; None for all.
        db: Database URL or path; None for the default.
        states: Only jobs whose latest attempt is in these states ("pending": no attempt yet).

    Returns:
        Columns study, arm, job, env, seed, budget, profile, epochs, state (of the latest attempt),
        attempts, attempt (latest id), last_epoch, started_at, ended_at, error, then one column per
        config field in dotted form ("aux.losses", "ddpg.tau", ...; lists become tuples).
    """
    a = Attempt.__table__
    n = (
        select(a.c.job_hash, func.max(a.c.attempt_no).label("n"), func.count().label("attempts"))
        .group_by(a.c.job_hash)
        .subquery("n")
    )
    last_epoch = select(func.max(Metric.epoch)).where(Metric.attempt_id == a.c.id).scalar_subquery()
    q = (
        select(
            Study.name.label("study"),
            StudyJob.arm.label("arm"),
            Job.hash.label("job"),
            Job.env_id.label("env"),
            Job.seed,
            Job.budget,
            Job.profile,
            Job.epochs,
            a.c.state,
            n.c.attempts,
            a.c.id.label("attempt"),
            last_epoch.label("last_epoch"),
            a.c.started_at,
            a.c.ended_at,
            a.c.error,
            Job.config_json,
        )
        .select_from(Job)
        .outerjoin(n, n.c.job_hash == Job.hash)
        .outerjoin(a, and_(a.c.job_hash == n.c.job_hash, a.c.attempt_no == n.c.n))
    )
    q = _in_study(q, study)
    with _connect(db) as conn:
        df = _read(q, conn, ["study", "arm", "env", "seed", "job"])
    df["state"] = df["state"].fillna("pending")
    df["attempts"] = df["attempts"].fillna(0).astype("int64")
    if states is not None:
        df = df[df["state"].isin(_check_states(states))].reset_index(drop=True)
    # a stored config leaves out fields added later while they hold their default (the hash stays
    # the same): those columns read as that default, not as missing
    defaults = dict(_flatten(RunConfig().to_dict()))
    config = pd.DataFrame(
        [defaults | dict(_flatten(json.loads(c))) for c in df.pop("config_json")], index=df.index
    )
    config = config[[c for c in sorted(config.columns) if c not in RUN_COLUMNS]]
    return pd.concat([df[RUN_COLUMNS], config], axis=1)


def _flatten(d: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, name + ".")  # an empty table (e.g. env.kwargs) adds no column
        elif isinstance(v, list):
            yield name, tuple(v)
        else:
            yield name, v
