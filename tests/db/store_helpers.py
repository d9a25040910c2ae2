"""Helpers for the store tests: configs, and worker functions that spawned processes can import."""

from __future__ import annotations

import os
from typing import Any

from roboaux_lab.config import BUDGETS, RunConfig, apply_overrides
from roboaux_lab.db import RunStore, init_db

KEYS = 10


def wipe_pg(url: str) -> None:
    """Empty a PostgreSQL database of every table and view of the store."""
    from sqlalchemy import create_engine, text

    from roboaux_lab.db.models import Base

    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("DROP VIEW IF EXISTS curves, runs"))
        Base.metadata.drop_all(conn)
        conn.execute(text("DROP TABLE IF EXISTS alembic_version"))
    engine.dispose()


def make_cfg(seed: int = 0, **overrides: Any) -> RunConfig:
    """A smoke-budget config with dotted overrides (no make_config: its name check imports torch)."""
    return apply_overrides(RunConfig(budget="smoke"), {**BUDGETS["smoke"], "seed": seed, **overrides})


def metrics(epoch: int) -> dict[str, float]:
    return {f"k/{i}": epoch + i / 100 for i in range(KEYS)}


def study_run(url: str, study: str, cfgs: list[RunConfig], worker: str, epochs: int) -> list[str]:
    """What one `roboaux study run` does: init, add the grid, then claim and run jobs until none is left."""
    init_db(url)
    done = []
    with RunStore(url) as store:
        store.add_jobs(cfgs, study)
        while jobs := store.claim_next(study, worker, os.getpid(), "host"):
            (job,) = jobs
            for epoch in range(1, epochs + 1):
                store.log_epoch(job.attempt_id, epoch, metrics(epoch))
                if epoch % 10 == 0:
                    store.heartbeat([job.attempt_id])
            store.log_episodes(job.attempt_id, epochs, "eval", [1.0, 2.0], [10, 20])
            store.finish_attempt(job.attempt_id, "succeeded")
            done.append(job.job_hash)
    return done


def slow_writer(url: str, study: str, epochs: int) -> int:
    """Log ``epochs`` epochs of the study's one job while someone else reads."""
    with RunStore(url) as store:
        (job,) = store.claim_next(study, "writer", os.getpid(), "host")
        for epoch in range(1, epochs + 1):
            store.log_epoch(job.attempt_id, epoch, metrics(epoch))
        store.finish_attempt(job.attempt_id, "succeeded")
    return epochs
