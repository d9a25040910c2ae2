"""Several processes on one store: nothing lost, nothing duplicated, never "database is locked"."""

from __future__ import annotations

import multiprocessing as mp
import subprocess
import sys
import time

import pandas as pd
from store_helpers import KEYS, make_cfg, slow_writer, study_run

from roboaux_lab.db import RunStore, curves, episodes

WORKERS, JOBS, EPOCHS = 4, 8, 60


def test_concurrent_study_runs_on_one_new_store(fresh_url: str) -> None:
    url = fresh_url  # no schema yet: the workers race to create it
    cfgs = [make_cfg(seed) for seed in range(JOBS)]
    with mp.get_context("spawn").Pool(WORKERS) as pool:
        done = pool.starmap(study_run, [(url, "grid", cfgs, f"w{i}", EPOCHS) for i in range(WORKERS)])

    claimed = [h for worker in done for h in worker]
    assert sorted(claimed) == sorted(c.config_hash() for c in cfgs)  # every job run exactly once
    with RunStore(url) as store:
        assert store.state_counts() == {"grid": {"succeeded": JOBS}}
        assert all(len(store.attempts(c.config_hash())) == 1 for c in cfgs)
    df = curves("grid", db=url)
    assert len(df) == JOBS * EPOCHS * KEYS
    assert not df.duplicated(["job", "epoch", "key"]).any()
    assert df.groupby("job")["epoch"].nunique().eq(EPOCHS).all()
    assert len(episodes("grid", db=url)) == JOBS * 2
    assert pd.read_sql("select count(*) as n from runs", url)["n"].item() == JOBS


def test_readers_do_not_disturb_a_running_writer(sqlite_url: str) -> None:
    epochs = 400
    with RunStore(sqlite_url) as store:
        store.add_job(make_cfg(), "live")
    with mp.get_context("spawn").Pool(1) as pool:
        result = pool.apply_async(slow_writer, (sqlite_url, "live", epochs))
        seen = [0]
        while not result.ready():  # read as fast as we can while it writes
            n = len(curves("live", keys=["k/0"], db=sqlite_url, states=("running", "succeeded")))
            assert n >= seen[-1]  # each read is a consistent snapshot: the curve only grows
            seen.append(n)
            time.sleep(0.005)
        assert result.get(timeout=60) == epochs
    assert len(curves("live", keys=["k/0"], db=sqlite_url)) == epochs
    assert len(seen) > 2  # we really did read while it wrote


def test_writer_import_stays_light() -> None:
    code = (
        "import sys, roboaux_lab.db as d, roboaux_lab.commands.db\n"
        "assert 'torch' not in sys.modules and 'pandas' not in sys.modules, sorted(sys.modules)\n"
        "d.curves\n"
        "assert 'torch' not in sys.modules and 'pandas' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
