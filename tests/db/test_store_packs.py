"""Packs in the store: pack keys across arms (and their refresh in old stores), claims with per-key
maxima and a claim order, and the measured per-env rates of ``study show``."""

from __future__ import annotations

import datetime as dt
import os

import pytest
from sqlalchemy import create_engine, func, select, update
from store_helpers import make_cfg

from roboaux_lab.config import RunConfig, pack_key
from roboaux_lab.db import ClaimedJob, RunStore
from roboaux_lab.db.models import Attempt, Job

ARMS = ([], ["tc"], ["caus"])


def claim(store: RunStore, study: str, pid: int | None = None, **kw: object) -> list[str]:
    got: list[ClaimedJob] = store.claim_next(study, "w0", pid or os.getpid(), "host", **kw)  # type: ignore[arg-type]
    return [j.job_hash for j in got]


def grid(env: str = "HalfCheetah-v5") -> list[RunConfig]:
    """3 arms x 2 seeds: one pack key."""
    return [make_cfg(seed, **{"aux.losses": a, "env.id": env}) for a in ARMS for seed in (0, 1)]


def test_jobs_of_different_arms_pack_together_up_to_the_bound(store: RunStore) -> None:
    hashes = store.add_jobs(grid(), "s")
    assert len({pack_key(c) for c in grid()}) == 1
    assert claim(store, "s", pack_max=4) == hashes[:4]  # two arms and a half in one claim
    assert claim(store, "s", pack_max=4) == hashes[4:]


def test_the_bound_can_be_per_pack_key(store: RunStore) -> None:
    cheetah, ant = grid(), grid("Ant-v5")
    hashes = store.add_jobs(cheetah + ant, "s")
    sizes = {pack_key(cheetah[0]): 6, pack_key(ant[0]): 2}
    assert claim(store, "s", pack_max=sizes) == hashes[:6]
    assert claim(store, "s", pack_max=sizes) == hashes[6:8]
    assert claim(store, "s", pack_max={}) == hashes[8:9]  # a key the mapping lacks: one job
    with pytest.raises(ValueError, match="pack_max"):
        claim(store, "s", pack_max={pack_key(ant[0]): 0})


def test_a_claim_order_replaces_the_study_order(store: RunStore) -> None:
    cheetah, ant = grid(), grid("Ant-v5")
    hashes = store.add_jobs(cheetah + ant, "s")
    other = store.add_job(make_cfg(7), "elsewhere")
    order = [other, *hashes[6:], *hashes[:6]]
    assert claim(store, "s", pack_max=3, order=order) == hashes[6:9]  # never a job of another study
    assert claim(store, "s", pack_max=6, order=order) == hashes[9:]
    assert claim(store, "s", pack_max=6, order=hashes[:2]) == hashes[:2]  # only the jobs it names
    assert store.job_states("elsewhere") == {other: "pending"}


def test_adding_a_study_again_refreshes_old_seed_only_pack_keys(db_url: str) -> None:
    cfgs = grid()
    store = RunStore(db_url)
    hashes = store.add_jobs(cfgs, "s")
    engine = create_engine(db_url)
    with engine.begin() as conn:  # what a store written before mixed packs holds
        for c in cfgs:
            conn.execute(
                update(Job).where(Job.hash == c.config_hash()).values(pack_key=c.without_seed().config_hash())
            )
    engine.dispose()
    assert len({store.get_job(h).pack_key for h in hashes}) == 3  # type: ignore[union-attr]
    assert claim(store, "s", pack_max=6) == hashes[:2]  # the old keys: one arm's seeds
    store.add_jobs(cfgs, "s")  # `study run` again
    assert {store.get_job(h).pack_key for h in hashes} == {pack_key(cfgs[0])}  # type: ignore[union-attr]
    assert claim(store, "s", pack_max=6) == hashes[2:]
    assert list(store.job_states("s")) == hashes  # the study's order is unchanged
    store.close()


def test_member_rates_divide_each_packs_wall_time_by_its_member_epochs(db_url: str) -> None:
    store = RunStore(db_url)
    cheetah = grid()[:3]
    hashes = store.add_jobs([*cheetah, make_cfg(0, **{"env.id": "Ant-v5"})], "s")
    pack = store.claim_next("s", "w0", 101, "host", pack_max={pack_key(cheetah[0]): 3})
    (ant,) = store.claim_next("s", "w1", 102, "host")
    t0 = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)
    for job, epochs in zip(pack, (3, 3, 1), strict=True):  # the third diverged after epoch 1
        for e in range(1, epochs + 1):
            store.log_epoch(job.attempt_id, e, {"x": 1.0})
        store.finish_attempt(job.attempt_id, "succeeded" if epochs == 3 else "diverged")
    store.log_epoch(ant.attempt_id, 1, {"x": 1.0})  # still running: its last heartbeat ends it
    engine = create_engine(db_url)
    with engine.begin() as conn:
        for job, end in zip(pack, (70, 70, 20), strict=True):
            when = dict(started_at=t0, ended_at=t0 + dt.timedelta(seconds=end))
            conn.execute(update(Attempt).where(Attempt.id == job.attempt_id).values(**when))
        conn.execute(
            update(Attempt)
            .where(Attempt.id == ant.attempt_id)
            .values(started_at=t0, heartbeat_at=t0 + dt.timedelta(seconds=9))
        )
    engine.dispose()
    rates = store.member_rates(hashes)
    steps = cheetah[0].loop.cycles * cheetah[0].loop.rollout_steps
    hc = rates["HalfCheetah-v5"]
    assert (hc.packs, hc.member_epochs, hc.member_steps) == (1, 7, 7 * steps)
    assert hc.seconds == pytest.approx(70.0) and hc.step_seconds == pytest.approx(10.0 / steps)
    assert rates["Ant-v5"].seconds == pytest.approx(9.0) and rates["Ant-v5"].member_epochs == 1
    assert hc.weighted_steps == hc.member_steps  # no weight: each member counts 1
    # a weight per member config scales its steps (studies/cost.py's arm factors, in study show)
    weighted = store.member_rates(hashes, lambda cfg: 1.0 + len(cfg["aux"]["losses"]))["HalfCheetah-v5"]
    want = sum((1.0 + len(c.aux.losses)) * n * steps for c, n in zip(cheetah, (3, 3, 1), strict=True))
    assert len({len(c.aux.losses) for c in cheetah}) > 1 and weighted.weighted_steps == pytest.approx(want)
    assert (weighted.seconds, weighted.member_steps) == (hc.seconds, hc.member_steps)
    assert store.member_rates(hashes[:0]) == {}
    store.close()


def test_a_claim_skips_a_pack_key_another_claimer_is_taking(db_url: str) -> None:
    """Two claims at once never split one key's jobs (PostgreSQL: an advisory lock per key; SQLite:
    the write transaction is exclusive, so the second claim simply comes after the first)."""
    cheetah, ant = grid(), grid("Ant-v5")
    with RunStore(db_url) as store:
        hashes = store.add_jobs(cheetah + ant, "s")
        if not db_url.startswith("postgresql"):
            assert claim(store, "s", pack_max=6) == hashes[:6]
            return
        engine = create_engine(db_url)
        with engine.begin() as other:  # a concurrent claimer holds the cheetah key's lock
            locked = other.execute(
                select(func.pg_try_advisory_xact_lock(func.hashtextextended(pack_key(cheetah[0]), 0)))
            ).scalar()
            assert locked
            assert claim(store, "s", pack_max=6) == hashes[6:]  # the other key, not cheetah's rows
        engine.dispose()
        assert claim(store, "s", pack_max=6) == hashes[:6]  # once released: the whole pack
