"""The RunStore contract, run on every configured backend (see conftest.py)."""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import struct
import threading
from pathlib import Path

import pytest
from store_helpers import make_cfg

from roboaux_lab.config import pack_key
from roboaux_lab.db import AttemptStateError, ClaimedJob, RunStore, StoreError, curves, episodes
from roboaux_lab.db.provenance import Provenance

HOST = "test-host"


def claim(store: RunStore, study: str, **kw: object) -> list[ClaimedJob]:
    return store.claim_next(study, "w0", os.getpid(), HOST, **kw)  # type: ignore[arg-type]


def claim_one(store: RunStore, study: str, **kw: object) -> ClaimedJob:
    (job,) = claim(store, study, **kw)
    return job


def bits(v: float) -> bytes:
    return struct.pack("<d", v)


# --- jobs and studies -----------------------------------------------------------------------


def test_same_config_is_one_job_across_overlapping_studies(store: RunStore) -> None:
    base, tc = make_cfg(0), make_cfg(0, **{"aux.losses": ["tc"]})
    h1 = store.add_job(base, "grid-a", "baseline")
    h2 = store.add_job(make_cfg(0), "grid-b", "no-aux")  # equal config built again: same job
    store.add_job(tc, "grid-b", "tc")
    assert h1 == h2 == base.config_hash()
    assert store.add_job(base, "grid-a", "baseline") == h1  # idempotent: no second link either
    assert list(store.job_states("grid-a")) == [h1]
    assert list(store.job_states("grid-b")) == [h1, tc.config_hash()]

    job = store.get_job(h1)
    assert job is not None
    assert (job.env_id, job.seed, job.budget, job.profile, job.epochs) == (
        "HalfCheetah-v5",
        0,
        "smoke",
        "thesis",
        3,
    )
    assert job.config_json == base.canonical_json()
    assert job.pack_key == pack_key(base) == pack_key(tc)  # aux losses leave the pack key


def test_a_job_finished_in_one_study_is_done_in_the_other(store: RunStore) -> None:
    h = store.add_job(make_cfg(0), "a", "x")
    store.add_job(make_cfg(0), "b", "y")
    job = claim_one(store, "a")
    store.finish_attempt(job.attempt_id, "succeeded")
    assert store.job_states("b") == {h: "succeeded"}
    assert claim(store, "b") == []


def test_ensure_study_keeps_latest_spec(store: RunStore) -> None:
    sid = store.ensure_study("s", '{"v": 1}')
    assert store.ensure_study("s", None) == sid
    assert store.get_study("s").spec_json == '{"v": 1}'  # type: ignore[union-attr]
    store.ensure_study("s", '{"v": 2}')
    assert store.get_study("s").spec_json == '{"v": 2}'  # type: ignore[union-attr]
    assert store.get_study("nope") is None


def test_unknown_study_is_a_clear_error(store: RunStore) -> None:
    with pytest.raises(StoreError, match="no study 'ghost'"):
        claim(store, "ghost")


# --- metrics --------------------------------------------------------------------------------


SPECIAL = {
    "nan": math.nan,
    "inf": math.inf,
    "-inf": -math.inf,
    "-0": -0.0,
    "tiny": 5e-324,
    "third": 1 / 3,
    "big": -1.7976931348623157e308,
}


def test_nan_inf_and_every_finite_float_round_trip_exactly(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    store.log_epoch(job.attempt_id, 1, {f"k/{k}": v for k, v in SPECIAL.items()})
    back = store.epoch_metrics(job.attempt_id)[1]
    for k, v in SPECIAL.items():
        got = back[f"k/{k}"]
        assert math.isnan(got) if math.isnan(v) else bits(got) == bits(v), k

    store.finish_attempt(job.attempt_id, "succeeded")
    frame = curves("s", db=store.url).set_index("key")["value"]
    for k, v in SPECIAL.items():
        got = float(frame[f"k/{k}"])
        assert math.isnan(got) if math.isnan(v) else bits(got) == bits(v), k


def test_replayed_epoch_overwrites_instead_of_duplicating(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    store.log_epoch(job.attempt_id, 1, {"a": 1.0, "b": 2.0})
    store.log_epoch(job.attempt_id, 1, {"a": 10.0, "c": math.nan})  # replay: new value, new key
    assert store.epoch_metrics(job.attempt_id)[1] == pytest.approx(
        {"a": 10.0, "b": 2.0, "c": math.nan}, nan_ok=True
    )
    store.finish_attempt(job.attempt_id, "succeeded")
    df = curves("s", db=store.url)
    assert len(df) == 3 and not df.duplicated(["job", "epoch", "key"]).any()


def test_bad_epoch_or_key_is_rejected_before_writing(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    with pytest.raises(ValueError, match="epoch"):
        store.log_epoch(job.attempt_id, -1, {"a": 1.0})
    with pytest.raises(ValueError, match="metric key"):
        store.log_epoch(job.attempt_id, 1, {"": 1.0})
    assert store.last_epoch(job.attempt_id) is None


def test_episodes_replace_a_replayed_epoch(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    store.log_episodes(job.attempt_id, 3, "eval", [1.0, 2.0, 3.0], [10, 20, 30])
    store.log_episodes(job.attempt_id, 3, "eval", [5.0, math.nan], [50, 60])  # replay with fewer
    with pytest.raises(ValueError, match="lengths"):
        store.log_episodes(job.attempt_id, 4, "eval", [1.0], [])
    store.finish_attempt(job.attempt_id, "succeeded")
    df = episodes("s", db=store.url)
    assert df["episode"].tolist() == [0, 1]
    assert df["return"].iloc[0] == 5.0 and math.isnan(df["return"].iloc[1])
    assert df["length"].tolist() == [50, 60]


def test_artifact_records_size_and_sha256(store: RunStore, tmp_path: Path) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    ckpt = tmp_path / "ckpt.pt"
    ckpt.write_bytes(b"weights" * 1000)
    art = store.add_artifact(job.attempt_id, "checkpoint", ckpt, epoch=2)
    assert (art.size_bytes, art.sha256) == (7000, hashlib.sha256(b"weights" * 1000).hexdigest())
    assert art.path == str(ckpt.absolute()) and art.epoch == 2
    assert store.artifacts(job.attempt_id) == [art]


# --- attempts: state machine ----------------------------------------------------------------


def test_finished_attempts_are_immutable(store: RunStore, tmp_path: Path) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    store.finish_attempt(job.attempt_id, "failed", error="ValueError: boom", traceback="Traceback ...")
    (tmp_path / "f").write_text("x")
    writes = [
        lambda: store.log_epoch(job.attempt_id, 1, {"a": 1.0}),
        lambda: store.log_episodes(job.attempt_id, 1, "eval", [1.0], [1]),
        lambda: store.add_artifact(job.attempt_id, "checkpoint", tmp_path / "f"),
        lambda: store.finish_attempt(job.attempt_id, "succeeded"),
    ]
    for write in writes:
        with pytest.raises(AttemptStateError, match="failed, not running"):
            write()
    att = store.get_attempt(job.attempt_id)
    assert att is not None and (att.state, att.error, att.traceback) == (
        "failed",
        "ValueError: boom",
        "Traceback ...",
    )
    with pytest.raises(ValueError, match="not a finished state"):
        store.finish_attempt(job.attempt_id, "running")


def test_claim_creates_running_attempt_with_worker_and_provenance(store: RunStore) -> None:
    h = store.add_job(make_cfg(), "s")
    prov = Provenance(
        "abc123", True, "3.11.7", "2.13.0", "1.0.0", "3.1.0", "0.1.0", "ignored", "roboaux study run x"
    )
    job = claim_one(store, "s", provenance=prov)
    assert (job.job_hash, job.attempt_no, job.previous_attempt_id, job.resumed_from_epoch) == (
        h,
        1,
        None,
        None,
    )
    assert job.config() == make_cfg()
    att = store.get_attempt(job.attempt_id)
    assert att is not None
    assert (att.state, att.worker, att.host, att.pid) == ("running", "w0", HOST, os.getpid())
    assert (att.git_commit, att.git_dirty, att.torch_version, att.command) == (
        "abc123",
        True,
        "2.13.0",
        "roboaux study run x",
    )
    assert att.started_at is not None and att.started_at.tzinfo is not None
    assert claim(store, "s") == []  # a running job belongs to its worker


def test_default_provenance_is_collected(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    att = store.get_attempt(claim_one(store, "s").attempt_id)
    assert att is not None and att.python_version and att.roboaux_version == "0.1.0"


@pytest.mark.parametrize(
    ("end_state", "runnable"),
    [("succeeded", False), ("diverged", False), ("cancelled", False), ("lost", True), ("interrupted", True)],
)
def test_which_finished_jobs_are_claimed_again(store: RunStore, end_state: str, runnable: bool) -> None:
    store.add_job(make_cfg(), "s")
    store.finish_attempt(claim_one(store, "s").attempt_id, end_state)
    again = claim(store, "s")
    assert len(again) == int(runnable)
    if runnable:
        assert again[0].attempt_no == 2


def test_failed_jobs_are_retried_max_retries_times(store: RunStore) -> None:
    h = store.add_job(make_cfg(), "s")
    tries = 0
    while jobs := claim(store, "s", max_retries=2):
        tries += 1
        store.finish_attempt(jobs[0].attempt_id, "failed", error=f"try {tries}")
    assert tries == 3  # the first try and two retries
    assert [a.state for a in store.attempts(h)] == ["failed"] * 3
    assert len(claim(store, "s", max_retries=3)) == 1  # a larger budget allows one more


def test_claims_follow_study_order_and_pack_mates(store: RunStore) -> None:
    cfgs = [make_cfg(seed, **{"ddpg.tau": tau}) for tau in (0.01, 0.02) for seed in (0, 1, 2)]
    hashes = store.add_jobs(cfgs, "grid", ["a"] * 3 + ["b"] * 3)
    first = claim(store, "grid", pack_max=2)
    assert [j.job_hash for j in first] == hashes[:2]  # two seeds of the first arm
    rest = claim(store, "grid", pack_max=5)
    assert [j.job_hash for j in rest] == hashes[2:3]  # pack mates only: tau changes the main step
    assert [j.job_hash for j in claim(store, "grid", pack_max=5)] == hashes[3:]
    with pytest.raises(ValueError, match="pack_max"):
        claim(store, "grid", pack_max=0)


def test_job_filter_restricts_claims_to_matching_hashes(store: RunStore) -> None:
    hashes = store.add_jobs([make_cfg(s) for s in range(3)], "s")
    got = claim(store, "s", pack_max=3, job_filter=[hashes[2][:12]])
    assert [j.job_hash for j in got] == [hashes[2]]


# --- liveness -------------------------------------------------------------------------------


def test_heartbeat_reports_attempts_that_stopped_running(store: RunStore) -> None:
    store.add_jobs([make_cfg(0), make_cfg(1)], "s")
    a, b = claim(store, "s", pack_max=2)
    store.finish_attempt(b.attempt_id, "succeeded")
    assert store.heartbeat([a.attempt_id, b.attempt_id]) == [b.attempt_id]
    assert store.heartbeat([]) == []


def test_reaper_marks_stale_attempts_lost_and_fences_their_writes(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    store.log_epoch(job.attempt_id, 1, {"a": 1.0})
    assert store.reap_lost(stale_after_s=3600) == 0
    assert store.reap_lost(stale_after_s=-1) == 1  # every heartbeat is older than "the future"
    att = store.get_attempt(job.attempt_id)
    assert att is not None and att.state == "lost" and att.ended_at is not None
    assert att.error == "lost: no heartbeat for -1 s after epoch 1; resumes from its checkpoint"
    with pytest.raises(AttemptStateError, match="lost"):
        store.log_epoch(job.attempt_id, 2, {"a": 1.0})
    assert store.heartbeat([job.attempt_id]) == [job.attempt_id]


def test_a_reaped_attempt_without_a_new_epoch_fails_so_its_retries_are_bounded(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    first = claim_one(store, "s", max_retries=1)
    for e in (1, 2):
        store.log_epoch(first.attempt_id, e, {"a": float(e)})
    store.reap_lost(stale_after_s=-1)  # progress: lost, resumable at no cost to the retries
    states = []
    while jobs := claim(store, "s", max_retries=1):  # each resume dies before finishing epoch 3
        (job,) = jobs
        assert job.resumed_from_epoch == 2
        assert store.reap_lost(stale_after_s=-1) == 1
        att = store.get_attempt(job.attempt_id)
        assert att is not None and att.error == "lost before finishing an epoch: no heartbeat for -1 s"
        states.append(att.state)
        assert len(states) < 10, "a job that never finishes an epoch was reclaimed without end"
    assert states == ["failed", "failed"]  # one try and max_retries = 1 retry


def test_settle_gone_ends_one_attempt_by_the_reapers_rule(store: RunStore) -> None:
    store.add_jobs([make_cfg(0), make_cfg(1)], "s")
    a, b = claim(store, "s", pack_max=2)
    store.log_epoch(a.attempt_id, 1, {"x": 1.0})
    assert store.settle_gone(a.attempt_id, "process 7 is gone")
    assert store.settle_gone(b.attempt_id, "process 7 is gone")
    assert not store.settle_gone(a.attempt_id, "again")  # no longer running: left as it was
    got_a, got_b = store.get_attempt(a.attempt_id), store.get_attempt(b.attempt_id)
    assert got_a is not None and got_b is not None
    assert got_a.state == "lost"
    assert got_a.error == "lost: process 7 is gone after epoch 1; resumes from its checkpoint"
    assert (got_b.state, got_b.error) == ("failed", "lost before finishing an epoch: process 7 is gone")


def test_reaper_marks_attempts_of_dead_processes_on_this_host_lost(store: RunStore) -> None:
    store.add_jobs([make_cfg(0), make_cfg(1)], "s")
    store.claim_next("s", "w0", 2**22 + 12345, HOST)  # no such pid (above the default pid_max)
    alive = claim_one(store, "s")
    assert store.reap_lost(stale_after_s=3600, host="other-host") == 0
    assert store.reap_lost(stale_after_s=3600, host=HOST) == 1
    assert store.get_attempt(alive.attempt_id).state == "running"  # type: ignore[union-attr]


# --- resume ---------------------------------------------------------------------------------


def test_resumed_job_reads_as_one_curve_with_every_epoch_once(store: RunStore) -> None:
    h = store.add_job(make_cfg(), "s", "arm")
    first = claim_one(store, "s")
    for e in range(1, 6):
        store.log_epoch(first.attempt_id, e, {"r": float(e), "loss": -float(e)})
    store.log_episodes(first.attempt_id, 5, "eval", [5.0], [100])
    store.reap_lost(stale_after_s=-1)

    second = claim_one(store, "s")
    assert (second.previous_attempt_id, second.resumed_from_epoch, second.attempt_no) == (
        first.attempt_id,
        5,
        2,
    )
    assert store.last_epoch(second.attempt_id) == 5  # the copied prefix
    for e in range(4, 7):  # resumed from an epoch-3 checkpoint: 4 and 5 are replayed
        store.log_epoch(second.attempt_id, e, {"r": 100.0 + e, "loss": -float(e)})
    store.finish_attempt(second.attempt_id, "interrupted")

    third = claim_one(store, "s")  # a second resume: its prefix holds both earlier attempts
    assert (third.resumed_from_epoch, third.attempt_no) == (6, 3)
    for e in range(7, 9):
        store.log_epoch(third.attempt_id, e, {"r": 100.0 + e, "loss": -float(e)})
    store.finish_attempt(third.attempt_id, "succeeded")

    df = curves("s", keys=["r"], db=store.url)
    assert df["epoch"].tolist() == list(range(1, 9))
    assert df["value"].tolist() == [1.0, 2.0, 3.0, 104.0, 105.0, 106.0, 107.0, 108.0]
    assert set(df["job"]) == {h} and set(df["arm"]) == {"arm"}
    assert len(episodes("s", db=store.url)) == 1  # copied forward too
    assert store.epoch_metrics(first.attempt_id)[5]["r"] == 5.0  # the old attempt is untouched


def test_set_resumed_from_drops_the_copies_it_will_recompute(store: RunStore, tmp_path: Path) -> None:
    store.add_job(make_cfg(), "s")
    first = claim_one(store, "s")
    ckpt = tmp_path / "e2.pt"
    ckpt.write_bytes(b"x")
    for e in range(1, 5):
        store.log_epoch(first.attempt_id, e, {"r": float(e)})
    store.add_artifact(first.attempt_id, "checkpoint", ckpt, epoch=2)
    store.finish_attempt(first.attempt_id, "interrupted")

    second = claim_one(store, "s")
    assert (second.checkpoint_path, second.checkpoint_epoch) == (str(ckpt.absolute()), 2)
    with pytest.raises(ValueError, match="up to 4"):
        store.set_resumed_from(second.attempt_id, 9)
    store.set_resumed_from(second.attempt_id, 2)
    assert sorted(store.epoch_metrics(second.attempt_id)) == [1, 2]
    assert store.get_attempt(second.attempt_id).resumed_from_epoch == 2  # type: ignore[union-attr]
    store.set_resumed_from(second.attempt_id, None)  # from scratch after all
    assert store.epoch_metrics(second.attempt_id) == {}
    store.finish_attempt(second.attempt_id, "lost")

    third = claim_one(store, "s")  # its predecessor started fresh: the old checkpoint is not its past
    assert (third.resumed_from_epoch, third.checkpoint_path) == (None, None)


# --- status queries -------------------------------------------------------------------------


def test_status_counts_running_attempts_and_last_error(store: RunStore) -> None:
    hashes = store.add_jobs([make_cfg(s) for s in range(4)], "s")
    a, b, c = claim(store, "s", pack_max=3)
    store.log_epoch(a.attempt_id, 1, {"r": 1.0})
    store.log_epoch(a.attempt_id, 2, {"r": 2.0})
    store.finish_attempt(b.attempt_id, "failed", error="RuntimeError: x", traceback="tb")
    store.finish_attempt(c.attempt_id, "diverged", error="non-finite critic loss at epoch 1")

    status = store.status("s")
    assert status.jobs == 4
    assert dict(status.counts) == {"running": 1, "failed": 1, "diverged": 1, "pending": 1}
    (run,) = status.running
    assert (run.attempt_id, run.job_hash, run.last_epoch, run.epochs, run.worker) == (
        a.attempt_id,
        hashes[0],
        2,
        3,
        "w0",
    )
    assert run.heartbeat_age_s is not None and 0 <= run.heartbeat_age_s < 60
    assert status.last_error is not None and status.last_error.error == "non-finite critic loss at epoch 1"
    assert store.state_counts() == {"s": dict(status.counts)}
    assert store.job_states("s") == dict(
        zip(hashes, ["running", "failed", "diverged", "pending"], strict=True)
    )


def test_heartbeat_thread_beside_epoch_writes(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    job = claim_one(store, "s")
    stop = threading.Event()
    errors: list[BaseException] = []

    def beat() -> None:
        try:
            while not stop.is_set():
                store.heartbeat([job.attempt_id])
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    thread = threading.Thread(target=beat)
    thread.start()
    try:
        for e in range(1, 51):
            store.log_epoch(job.attempt_id, e, {"a": float(e), "b": -float(e)})
    finally:
        stop.set()
        thread.join()
    assert errors == [] and store.last_epoch(job.attempt_id) == 50


def test_store_pickles_without_its_engine(store: RunStore) -> None:
    store.add_job(make_cfg(), "s")
    clone = pickle.loads(pickle.dumps(store))
    assert clone.url == store.url and clone._engines == {}
    assert list(clone.job_states("s")) == [make_cfg().config_hash()]
    clone.close()
