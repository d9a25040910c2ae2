"""Leases that hold across hosts, on SQLite and PostgreSQL: a fresh token per claim, writes fenced by
(attempt id, token), heartbeats and expiry on the database's clock; stop requests and ``pruned``;
what workers anywhere ask the store (runnable studies and jobs, a study's jobs)."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

import pytest
from store_helpers import make_cfg, wipe_pg

from roboaux_lab.db import AttemptStateError, ClaimedJob, LeaseLostError, RunStore, init_db
from roboaux_lab.db import queries as q


def claim(store: RunStore, study: str, **kw: object) -> list[ClaimedJob]:
    return store.claim_next(study, "w0", os.getpid(), "host", **kw)  # type: ignore[arg-type]


def test_each_claim_gets_a_fresh_random_lease_token(store: RunStore) -> None:
    store.add_jobs([make_cfg(0), make_cfg(1)], "s")
    a, b = claim(store, "s", pack_max=2)
    assert a.lease_token and b.lease_token and a.lease_token != b.lease_token
    assert len(a.lease_token) == 32 and int(a.lease_token, 16) >= 0  # 128 random bits, hex
    store.finish_attempt(a.attempt_id, "interrupted")
    (again,) = claim(store, "s")
    assert again.attempt_no == 2 and again.lease_token not in (a.lease_token, b.lease_token)
    record = store.get_attempt(again.attempt_id)
    assert record is not None and record.lease_token == again.lease_token


def test_a_write_with_a_stale_token_is_refused_and_the_new_owner_keeps_the_job(
    store: RunStore, tmp_path: Path
) -> None:
    h = store.add_job(make_cfg(), "s")
    (old,) = claim(store, "s")
    store.log_epoch(old.attempt_id, 1, {"a": 1.0}, token=old.lease_token)
    assert store.reap_lost(stale_after_s=-1) == 1  # presumed dead (a pause, a partition)
    (new,) = claim(store, "s")
    store.log_epoch(new.attempt_id, 2, {"a": 2.0}, token=new.lease_token)
    ckpt = tmp_path / "ckpt.pt"
    ckpt.write_bytes(b"x")
    writes = (
        lambda: store.log_epoch(old.attempt_id, 2, {"a": -1.0}, token=old.lease_token),
        lambda: store.log_episodes(old.attempt_id, 2, "eval", [0.0], [1], token=old.lease_token),
        lambda: store.add_artifact(old.attempt_id, "checkpoint", ckpt, 2, token=old.lease_token),
        lambda: store.set_resumed_from(old.attempt_id, None, token=old.lease_token),
        lambda: store.finish_attempt(old.attempt_id, "succeeded", token=old.lease_token),
    )
    for write in writes:
        with pytest.raises(LeaseLostError, match=r"lease lost on attempt \d+ of job .*: it is lost"):
            write()
    assert issubclass(LeaseLostError, AttemptStateError)  # the runner's old handler still stops it
    assert store.heartbeat([old.attempt_id], {old.attempt_id: old.lease_token}) == [old.attempt_id]
    assert store.epoch_metrics(new.attempt_id) == {1: {"a": 1.0}, 2: {"a": 2.0}}
    assert store.artifacts(old.attempt_id) == []
    assert [a.state for a in store.attempts(h)] == ["lost", "running"]


def test_a_running_attempt_refuses_a_token_it_did_not_issue(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    (job,) = claim(store, "s")
    before = store.get_attempt(job.attempt_id)
    with pytest.raises(LeaseLostError, match="another claim holds it"):
        store.log_epoch(job.attempt_id, 1, {"a": 1.0}, token="0" * 32)
    assert store.heartbeat([job.attempt_id], {job.attempt_id: "0" * 32}) == [job.attempt_id]
    after = store.get_attempt(job.attempt_id)
    assert store.epoch_metrics(job.attempt_id) == {}
    assert before is not None and after is not None and after.heartbeat_at == before.heartbeat_at
    assert store.heartbeat([job.attempt_id], {job.attempt_id: job.lease_token or ""}) == []


def test_stop_requests_hold_a_job_back_and_a_pruned_one_resumes_once_cleared(store: RunStore) -> None:
    a, b, c = store.add_jobs([make_cfg(s) for s in range(3)], "s")
    (first,) = claim(store, "s")
    store.log_epoch(first.attempt_id, 1, {"a": 1.0})
    assert store.request_stop([a, b, "unknown"]) == 2
    assert store.request_stop([a]) == 0  # idempotent
    assert store.stop_requests([a, b, c]) == {a, b}
    assert store.runnable_jobs("s") == [c]
    store.finish_attempt(first.attempt_id, "pruned", error="pruned at epoch 1")
    assert [j.job_hash for j in claim(store, "s", pack_max=3)] == [c]  # a and b are held back
    assert claim(store, "s") == []
    assert store.clear_stop([a, b]) == 2 and store.stop_requests([a, b, c]) == set()
    resumed = claim(store, "s", pack_max=2)
    assert [j.job_hash for j in resumed] == [a, b]
    assert resumed[0].attempt_no == 2 and resumed[0].resumed_from_epoch == 1  # pruned keeps its epochs
    assert [x.state for x in store.attempts(a)] == ["pruned", "running"]


def test_what_workers_anywhere_ask_the_store(store: RunStore) -> None:
    old = store.add_jobs([make_cfg(0), make_cfg(1)], "old", ["x", "x"])
    new = store.add_jobs([make_cfg(2), make_cfg(0)], "new", ["y", "z"])
    assert new[1] == old[0]  # one job, two studies
    assert store.runnable_studies() == ["old", "new"]  # oldest first
    for job in claim(store, "old", pack_max=2):
        store.finish_attempt(job.attempt_id, "succeeded")
    assert store.runnable_studies() == ["new"] and store.runnable_jobs("new") == [new[0]]
    links = store.study_jobs("new")
    assert [(r.job.hash, r.arm, r.position) for r in links] == [(new[0], "y", 0), (new[1], "z", 1)]
    assert store.known_jobs([*old, "nope"]) == set(old)


def test_the_database_clock_stamps_claims_heartbeats_and_expiry(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    (job,) = claim(store, "s")
    store.heartbeat([job.attempt_id])
    att = store.get_attempt(job.attempt_id)
    assert att is not None and att.heartbeat_at is not None
    assert abs((store.now() - att.heartbeat_at).total_seconds()) < 30
    assert store.reap_lost(stale_after_s=30) == 0


def test_postgresql_leases_ignore_a_workers_skewed_clock(
    pg_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A worker whose clock is two hours behind still stamps the server's time, so a reaper with a
    true clock does not reap it, and one two hours ahead does not keep a dead worker alive."""
    wipe_pg(pg_url)
    init_db(pg_url)
    with RunStore(pg_url) as store:
        store.add_jobs([make_cfg(0), make_cfg(1)], "s")
        true_now = store.now()
        for skew in (dt.timedelta(hours=-2), dt.timedelta(hours=2)):
            monkeypatch.setattr(q, "utcnow", lambda skew=skew: dt.datetime.now(dt.UTC) + skew)
            (job,) = claim(store, "s")
            store.heartbeat([job.attempt_id])
            att = store.get_attempt(job.attempt_id)
            assert att is not None and att.heartbeat_at is not None and att.started_at is not None
            assert abs((att.heartbeat_at - true_now).total_seconds()) < 60
            assert abs((att.started_at - true_now).total_seconds()) < 60
            assert store.reap_lost(stale_after_s=600) == 0
