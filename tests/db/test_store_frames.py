"""The pandas API and the SQL views that mirror it."""

from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd
import pytest
from store_helpers import make_cfg

from roboaux_lab.db import RunStore, curves, episodes, final_scores, runs
from roboaux_lab.db.frames import CURVE_COLUMNS

KEY = "rollout/return_history"


def run_job(store: RunStore, study: str, values: list[float], end: str = "succeeded", **kw: object) -> str:
    """Claim the study's next job, log ``values`` as epochs 1.., and end it in ``end``."""
    (job,) = store.claim_next(study, "w", os.getpid(), "h", **kw)  # type: ignore[arg-type]
    for epoch, v in enumerate(values, start=1):
        store.log_epoch(job.attempt_id, epoch, {KEY: v, "aux/critic/caus": v / 10, "grads/actor": 1.0})
    if end != "running":
        store.finish_attempt(job.attempt_id, end)
    return job.job_hash


@pytest.fixture
def grid(store: RunStore) -> RunStore:
    """Two arms x two seeds: one job each succeeded, diverged, running, and pending."""
    cfgs = [make_cfg(s, **{"aux.losses": losses}) for losses in ([], ["caus"]) for s in (0, 1)]
    store.add_jobs(cfgs, "g", ["baseline", "baseline", "caus", "caus"])
    run_job(store, "g", [1.0, 2.0, 3.0, 4.0])
    run_job(store, "g", [5.0, math.nan], end="diverged")
    run_job(store, "g", [7.0], end="running")
    return store


def test_curves_are_tidy_and_complete(grid: RunStore) -> None:
    df = curves("g", keys=[KEY], db=grid.url)
    assert list(df.columns) == CURVE_COLUMNS
    assert df["epoch"].tolist() == [1, 2, 3, 4]  # only the succeeded job by default, every epoch
    row = df.iloc[0]
    assert (row["study"], row["arm"], row["env"], row["seed"]) == ("g", "baseline", "HalfCheetah-v5", 0)
    assert df["seed"].dtype == np.int64 and df["value"].dtype == np.float64
    assert set(curves("g", db=grid.url)["key"]) == {KEY, "aux/critic/caus", "grads/actor"}


def test_curves_can_include_other_states(grid: RunStore) -> None:
    df = curves("g", keys=[KEY], db=grid.url, states=("succeeded", "diverged", "running"), with_attempt=True)
    assert df.groupby("state")["epoch"].max().to_dict() == {"succeeded": 4, "diverged": 2, "running": 1}
    assert math.isnan(df[df["state"] == "diverged"]["value"].iloc[-1])
    with pytest.raises(ValueError, match="unknown attempt states"):
        curves("g", db=grid.url, states=("done",))


def test_runs_flattens_config_and_reports_state(grid: RunStore) -> None:
    df = runs("g", db=grid.url)
    assert len(df) == 4
    assert df["state"].tolist() == ["succeeded", "diverged", "running", "pending"]
    assert df["aux.losses"].tolist() == [(), (), ("caus",), ("caus",)]
    assert (df["ddpg.tau"] == 0.001).all() and (df["loop.epochs"] == 3).all()
    assert df["attempts"].tolist() == [1, 1, 1, 0]
    assert df["last_epoch"].tolist()[:3] == [4, 2, 1]
    assert runs("g", db=grid.url, states=["pending"])["seed"].tolist() == [1]


def test_runs_reads_fields_left_out_of_the_stored_config_as_their_default(store: RunStore) -> None:
    # fields added after schema 1 are not stored while they hold their default (the hash stays)
    store.add_jobs([make_cfg(0), make_cfg(1, **{"ddpg.exploration": "gaussian"})], "g", ["param", "gauss"])
    df = runs("g", db=store.url)
    by_arm = dict(zip(df["arm"], df["ddpg.exploration"], strict=True))
    assert by_arm == {"param": "param", "gauss": "gaussian"}
    assert df["ddpg.action_noise_std"].tolist() == [0.2, 0.2] and df["net.init"].tolist() == ["glorot"] * 2


def test_final_scores_average_the_last_epochs(grid: RunStore) -> None:
    df = final_scores("g", key=KEY, last=2, db=grid.url)
    assert df[["arm", "seed", "score", "epochs", "last_epoch"]].values.tolist() == [
        ["baseline", 0, 3.5, 2, 4]
    ]
    both = final_scores("g", key=KEY, last=3, db=grid.url, states=("succeeded", "diverged"))
    assert both["score"].iloc[0] == 3.0 and math.isnan(both["score"].iloc[1])  # NaN is not skipped
    assert final_scores("nothing-here", db=grid.url).empty


def test_episodes_frame(store: RunStore) -> None:
    store.add_job(make_cfg(), "e", "arm")
    (job,) = store.claim_next("e", "w", 1, "h")
    store.log_episodes(job.attempt_id, 3, "eval", [10.0, -math.inf], [1000, 17])
    store.log_episodes(job.attempt_id, 3, "train", [1.0], [5])
    store.finish_attempt(job.attempt_id, "succeeded")
    df = episodes("e", kind="eval", db=store.url)
    assert df["return"].tolist() == [10.0, -math.inf] and df["length"].tolist() == [1000, 17]
    assert len(episodes(db=store.url)) == 3


def test_jobs_in_two_studies_appear_once_per_study(store: RunStore) -> None:
    store.add_job(make_cfg(), "a", "x")
    store.add_job(make_cfg(), "b", "y")
    run_job(store, "a", [1.0, 2.0])
    assert len(curves("b", keys=[KEY], db=store.url)) == 2
    df = curves(keys=[KEY], db=store.url)
    assert df.groupby(["study", "arm"]).size().to_dict() == {("a", "x"): 2, ("b", "y"): 2}


def test_views_match_the_api(grid: RunStore) -> None:
    api = curves(db=grid.url)
    view = pd.read_sql("SELECT * FROM curves", grid.url)
    assert list(view.columns) == CURVE_COLUMNS
    order = ["study", "arm", "job", "key", "epoch"]
    pd.testing.assert_frame_equal(
        view.sort_values(order, ignore_index=True),
        api.sort_values(order, ignore_index=True),
        check_dtype=False,
    )

    view_runs = pd.read_sql("SELECT * FROM runs ORDER BY seed, arm", grid.url)
    api_runs = runs(db=grid.url).sort_values(["seed", "arm"], ignore_index=True)
    assert view_runs["state"].tolist() == api_runs["state"].tolist()
    assert view_runs["last_epoch"].fillna(-1).tolist() == api_runs["last_epoch"].fillna(-1).tolist()
    assert view_runs["config_json"].str.contains('"schema_version":1').all()


def test_plain_sqlite_url_string_works_with_read_sql(sqlite_url: str) -> None:
    with RunStore(sqlite_url) as store:
        store.add_job(make_cfg(), "s")
        run_job(store, "s", [1.0, math.inf])
    df = pd.read_sql("select * from curves where key = 'rollout/return_history'", sqlite_url)
    assert df["value"].tolist() == [1.0, math.inf]


def test_an_empty_store_gives_empty_frames_with_their_columns(store: RunStore) -> None:
    for read in (curves, runs, final_scores, episodes):
        df = read(db=store.url)
        assert df.empty and {"study", "arm", "job"} <= set(df.columns), read.__name__


def test_final_scores_skip_the_nans_before_a_key_first_holds_a_number(store: RunStore) -> None:
    # rollout/return_history is NaN until the first episode ends; a NaN after that still counts
    store.add_job(make_cfg(), "lead", "arm")
    (claim,) = store.claim_next("lead", "w", 1, "h")
    for epoch, v in enumerate([math.nan, math.nan, 2.0, 4.0], start=1):
        store.log_epoch(claim.attempt_id, epoch, {KEY: v, "other": math.nan if epoch == 4 else 1.0})
    store.finish_attempt(claim.attempt_id, "succeeded")
    df = final_scores("lead", key=KEY, last=10, db=store.url)
    assert df[["score", "epochs", "last_epoch"]].values.tolist() == [[3.0, 2, 4]]
    assert math.isnan(final_scores("lead", key="other", last=10, db=store.url)["score"].iloc[0])
