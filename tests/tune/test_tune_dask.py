"""``tune run --executor dask``: the sweep's jobs pulled by ``roboaux worker`` slots on a Dask
LocalCluster at 127.0.0.1 (SQLite: every worker on this host), real tiny Pendulum training."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from study_helpers import TINY_BASE
from sweep_helpers import write_sweep
from typer.testing import CliRunner

from roboaux_lab.commands.app import app
from roboaux_lab.db import RunStore
from roboaux_lab.db.frames import runs
from roboaux_lab.tune import optuna_storage, trial_cells

distributed = pytest.importorskip("distributed")


def _sweep(folder: Path, trials: int, **fields: object) -> None:
    """Sweep "d": lambda searched on Pendulum-v1, one seed, the smoke budget."""
    search = {"aux.lam": {"type": "float", "low": 1.0, "high": 100.0, "log": True}}
    spec = {"name": "d", "envs": ["Pendulum-v1"], "seeds": [0], "budget": "smoke", "trials": trials}
    write_sweep(folder, {**spec, "search": search, **fields})


@pytest.mark.slow
def test_a_sweep_on_dask_slots(tmp_path: Path, cluster: object) -> None:
    _sweep(tmp_path, 3, base={**TINY_BASE, "aux.losses": ["caus"], "loop.epochs": 3}, pruner="none")
    db = tmp_path / "db" / "store.sqlite"
    args = ["tune", "run", "d", "--studies-dir", str(tmp_path), "--db", str(db), "--poll", "0.5"]
    args += ["--runs-dir", str(tmp_path / "runner"), "--executor", "dask"]
    args += ["--scheduler", cluster.scheduler_address]  # type: ignore[attr-defined]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    trials = optuna.load_study(study_name="d", storage=optuna_storage(str(db))).get_trials()
    assert len(trials) == 3 and {t.state.name for t in trials} == {"COMPLETE"}
    table = runs(study="d", db=str(db))
    assert set(table["state"]) == {"succeeded"}
    assert set(table[table["arm"] != "no aux"]["job"]) == {
        c.job for t in trials for c in trial_cells(t.user_attrs)
    }
    store = RunStore(str(db))
    workers = {a.worker for j in table["job"] for a in store.attempts(j)}
    assert all(str(w).startswith("dask:") for w in workers), workers  # trained in the Dask slots


def test_a_scheduler_without_dask_is_one_line(tmp_path: Path) -> None:
    _sweep(tmp_path, 1)
    db = tmp_path / "store.sqlite"
    args = ["tune", "run", "d", "--studies-dir", str(tmp_path), "--db", str(db), "--scheduler", "tcp://h:1"]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 2 and "--scheduler is for --executor dask, not pool" in result.output
    assert not db.exists()  # nothing stored
