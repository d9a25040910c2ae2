"""copy_store: a whole store moved between SQLite and PostgreSQL without loss, refusals, merge."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from sqlalchemy import select
from store_helpers import make_cfg

from roboaux_lab.db import STATES, RunStore, curves, episodes, init_db, runs
from roboaux_lab.db.copy import TABLES, CopySummary, copy_store
from roboaux_lab.db.engine import make_engine, resolve_url
from roboaux_lab.db.errors import SchemaError, StoreError, StoreNotFoundError
from roboaux_lab.db.models import Base

ODD = [math.nan, math.inf, -math.inf, -0.0, 1e-308, 0.1 + 0.2]


def _epochs(store: RunStore, attempt_id: int, epochs: range) -> None:
    for e in epochs:
        odd = ODD[e % len(ODD)]
        store.log_epoch(
            attempt_id, e, {"rollout/return_history": odd, "aux/critic/caus": e / 3, f"e/{e}": 1.0}
        )
        store.log_episodes(attempt_id, e, "eval", [odd, e * 1.5], [10, 20 + e])


def build(url: str, files: Path) -> str:
    """Two studies sharing a job; a job resumed once (2 chained attempts), a failed, a running and
    a pending job; NaN, +-inf and -0.0 in metrics and returns; checkpoint artifacts."""
    url = init_db(url)
    files.mkdir(exist_ok=True)
    with RunStore(url) as st:
        st.add_jobs([make_cfg(0), make_cfg(1), make_cfg(2)], "alpha", ["a", "a", "b"])
        st.add_jobs([make_cfg(1), make_cfg(3)], "beta", ["x", "y"])
        st.ensure_study("beta", '{"arms": ["x", "y"]}')
        (first,) = st.claim_next("alpha", "w0", os.getpid(), "h0")
        _epochs(st, first.attempt_id, range(1, 4))
        ckpt = files / "ckpt-3.pt"
        ckpt.write_bytes(b"state after epoch 3")
        st.add_artifact(first.attempt_id, "checkpoint", ckpt, epoch=3)
        st.finish_attempt(first.attempt_id, "interrupted")
        (second,) = st.claim_next("alpha", "w1", os.getpid(), "h1")
        assert second.previous_attempt_id == first.attempt_id and second.resumed_from_epoch == 3
        _epochs(st, second.attempt_id, range(4, 7))
        st.add_artifact(second.attempt_id, "replay", ckpt, epoch=6)
        st.finish_attempt(second.attempt_id, "succeeded")
        (failed,) = st.claim_next("alpha", "w0", os.getpid(), "h0")
        _epochs(st, failed.attempt_id, range(1, 2))
        st.finish_attempt(failed.attempt_id, "failed", error="boom", traceback="Traceback ...\nboom")
        (running,) = st.claim_next("alpha", "w0", os.getpid(), "h0", max_retries=0)
        _epochs(st, running.attempt_id, range(1, 3))
    return url


def dump(url: str) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table with ids replaced by what they name (ids may be renumbered)."""
    engine = make_engine(resolve_url(url), readonly=True)
    t = Base.metadata.tables
    try:
        with engine.connect() as c:
            att = {r.id: (r.job_hash, r.attempt_no) for r in c.execute(select(t["attempts"]))}
            names = {
                "key_id": dict(c.execute(select(t["metric_keys"].c.id, t["metric_keys"].c.name)).all()),
                "study_id": dict(c.execute(select(t["studies"].c.id, t["studies"].c.name)).all()),
                "attempt_id": att,
                "previous_attempt_id": att | {None: None},
            }
            out = {}
            for name, table in t.items():
                rows = []
                for r in c.execute(select(table)).mappings():
                    row = {k: names[k][v] if k in names else v for k, v in r.items() if k != "id"}
                    rows.append(tuple((k, repr(v) if isinstance(v, float) else v) for k, v in row.items()))
                out[name] = sorted(rows, key=repr)
            return out
    finally:
        engine.dispose()


def frames(url: str) -> dict[str, pd.DataFrame]:
    return {
        "curves": curves(db=url, states=STATES),
        "runs": runs(db=url).drop(columns="attempt"),  # the latest attempt's id: renumbered
        "episodes": episodes(db=url, states=STATES),
    }


def test_round_trip_through_each_backend_is_lossless(fresh_url: str, tmp_path: Path) -> None:
    a = build(f"sqlite:///{tmp_path / 'a.sqlite'}", tmp_path / "files")
    b = f"sqlite:///{tmp_path / 'b.sqlite'}"
    seen: list[tuple[str, int, int]] = []
    there = copy_store(a, fresh_url, progress=lambda *p: seen.append(p))
    back = copy_store(fresh_url, b)
    assert there == back == CopySummary(2, 4, 4, there.metric_rows, there.episodes, 2)
    assert there.metric_rows == len(dump(a)["metrics"]) > 0 and there.episodes == len(dump(a)["episodes"])
    original = dump(a)
    assert all(original[name] for name in TABLES)  # every table is exercised
    assert dump(fresh_url) == original and dump(b) == original
    for name, frame in frames(a).items():
        pd.testing.assert_frame_equal(frames(fresh_url)[name], frame, check_exact=True)
        pd.testing.assert_frame_equal(frames(b)[name], frame, check_exact=True)
    c = curves(db=b, keys=["rollout/return_history"], states=STATES)["value"].tolist()
    assert {repr(v) for v in c} >= {"nan", "inf", "-inf", "-0.0"}  # exact, sign of zero included
    assert {name for name, _, _ in seen} == set(TABLES)
    assert all(done == total for name, done, total in seen if name == "metrics")  # one chunk here


def test_chains_follow_renumbered_ids(tmp_path: Path) -> None:
    a = build(f"sqlite:///{tmp_path / 'a.sqlite'}", tmp_path / "files")
    b = init_db(f"sqlite:///{tmp_path / 'b.sqlite'}")
    with RunStore(b) as st:  # take ids 1..3 in the target so the copy's ids differ from the source's
        st.add_job(make_cfg(9), "burner")
        for _ in range(3):
            (j,) = st.claim_next("burner", "w", 1, "h")
            st.finish_attempt(j.attempt_id, "interrupted")
    summary = copy_store(a, b, merge=True)
    assert summary.attempts == 4 and summary.jobs_present == 0
    engine = make_engine(b, readonly=True)
    attempts = Base.metadata.tables["attempts"]
    with engine.connect() as c:
        rows = {r.id: r for r in c.execute(select(attempts))}
    engine.dispose()
    (resumed,) = [
        r for r in rows.values() if r.previous_attempt_id is not None and r.job_hash != rows[1].job_hash
    ]
    prev = rows[resumed.previous_attempt_id]
    assert prev.job_hash == resumed.job_hash and prev.attempt_no == 1 and prev.state == "interrupted"


def test_non_empty_target_is_refused_and_left_as_it_was(fresh_url: str, tmp_path: Path) -> None:
    a = build(f"sqlite:///{tmp_path / 'a.sqlite'}", tmp_path / "files")
    target = init_db(fresh_url)
    with RunStore(target) as st:
        st.add_job(make_cfg(7), "mine")
    before = dump(target)
    with pytest.raises(StoreError, match=r"is not empty \(1 studies, 1 jobs\).*merge"):
        copy_store(a, target)
    assert dump(target) == before


def test_merge_dedupes_jobs_by_hash_and_studies_by_name(fresh_url: str, tmp_path: Path) -> None:
    a = build(f"sqlite:///{tmp_path / 'a.sqlite'}", tmp_path / "files")
    target = init_db(fresh_url)
    with RunStore(target) as st:
        # seed 0 (succeeded in the source) has an attempt here; seed 2 (running there) has none
        st.add_jobs([make_cfg(0), make_cfg(2), make_cfg(8)], "alpha", ["a", "b", "z"])
        (mine,) = st.claim_next("alpha", "t", 1, "h")
        st.log_epoch(mine.attempt_id, 1, {"rollout/return_history": 42.0})
        st.finish_attempt(mine.attempt_id, "succeeded")
    summary = copy_store(a, target, merge=True)
    assert summary == CopySummary(1, 2, 2, summary.metric_rows, summary.episodes, 0, 1, 2, 2)
    assert "skipped 2 attempts" in summary.line()
    r = runs(db=target)
    alpha = r[r.study == "alpha"].set_index("seed")
    assert alpha.loc[0, "attempts"] == 1 and alpha.loc[0, "state"] == "succeeded"  # the target's own
    assert alpha.loc[2, "state"] == "running"  # the source's attempt of a job with none here
    assert sorted(r[r.study == "beta"].seed) == [1, 3]
    assert len(r) == len(runs(db=a)) + 1  # the union: the target's seed 8 besides the source's links
    got = curves(db=target, keys=["rollout/return_history"])
    assert got[got.seed == 0]["value"].tolist() == [42.0]
    engine = make_engine(target, readonly=True)
    links, studies = Base.metadata.tables["study_jobs"], Base.metadata.tables["studies"]
    q = select(links.c.job_hash).join(studies).where(studies.c.name == "alpha").order_by(links.c.position)
    with engine.connect() as c:
        order = c.scalars(q).all()
    engine.dispose()
    seeds = {make_cfg(s).config_hash(): s for s in range(10)}
    assert [seeds[h] for h in order] == [0, 2, 8, 1]  # the target's order, then the new link
    again = copy_store(a, target, merge=True)  # idempotent: nothing new the second time
    assert (again.studies, again.jobs, again.attempts, again.metric_rows) == (0, 0, 0, 0)


def test_missing_newer_and_unversioned_sources_are_refused(tmp_path: Path) -> None:
    target = tmp_path / "t.sqlite"
    with pytest.raises(StoreNotFoundError, match="no database at"):
        copy_store(str(tmp_path / "none.sqlite"), str(target))
    a = init_db(f"sqlite:///{tmp_path / 'a.sqlite'}")
    engine = make_engine(a)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0099'")
    engine.dispose()
    with pytest.raises(SchemaError, match="0099, newer"):
        copy_store(a, str(target))
    assert not target.exists()


def test_newer_target_and_bad_urls_are_refused(tmp_path: Path) -> None:
    a = build(f"sqlite:///{tmp_path / 'a.sqlite'}", tmp_path / "files")
    t = init_db(f"sqlite:///{tmp_path / 't.sqlite'}")
    engine = make_engine(t)
    with engine.begin() as conn:
        conn.exec_driver_sql("UPDATE alembic_version SET version_num = '0099'")
    engine.dispose()
    with pytest.raises(SchemaError, match="newer"):
        copy_store(a, t, merge=True)
    with pytest.raises(ValueError, match="unsupported database 'mysql'"):
        copy_store(a, "mysql://u@localhost/db")
    with pytest.raises(ValueError, match="same store"):
        copy_store(a, str(tmp_path / "a.sqlite"))
    with pytest.raises(StoreError, match="cannot reach"):
        copy_store("postgresql+psycopg://u@127.0.0.1:1/db", t)


def test_every_table_of_the_schema_is_copied() -> None:
    assert set(TABLES) == set(Base.metadata.tables)
