"""Shared pieces of the runner tests: stores, study files, reference curves, the CLI in a subprocess."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.config import RunConfig
from roboaux_lab.db import RunStore, init_db
from roboaux_lab.train.loop import train_pack
from roboaux_lab.train.sink import MemorySink

TIMING = ("perf/", "total/duration")
REPO = Path(__file__).resolve().parents[2]
CLI = "import sys; from roboaux_lab.commands.study import study_app; sys.exit(study_app())"


def new_store(tmp_path: Path, name: str = "store.sqlite") -> RunStore:
    url = f"sqlite:///{tmp_path / name}"
    init_db(url)
    return RunStore(url)


def _drop_timing(metrics: Mapping[str, float]) -> dict[str, float]:
    return {k: v for k, v in metrics.items() if not k.startswith(TIMING)}


def reference_curve(cfg: RunConfig) -> dict[int, dict[str, float]]:
    """The job's metrics from one uninterrupted in-process run, timing keys left out."""
    sink = MemorySink()
    train_pack([cfg], sink)
    return {ep: _drop_timing(m) for _, ep, m in sink.epochs}


def assert_same_curve(
    stored: Mapping[int, Mapping[str, float]], ref: Mapping[int, Mapping[str, float]]
) -> None:
    assert sorted(stored) == sorted(ref), f"epochs {sorted(stored)} != {sorted(ref)}"
    for ep in ref:
        got = _drop_timing(stored[ep])
        assert got.keys() == ref[ep].keys(), ep
        for k, v in ref[ep].items():
            assert got[k] == v or (math.isnan(got[k]) and math.isnan(v)), f"epoch {ep} {k}: {got[k]} != {v}"


def cli_process(args: Sequence[str], cwd: Path, **kw: Any) -> subprocess.Popen[str]:
    """``roboaux study ARGS`` as a subprocess (a coordinator of its own)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("ROBOAUX_DB", None)
    return subprocess.Popen(
        [sys.executable, "-c", CLI, *args],
        cwd=cwd,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        **kw,
    )


def worker_process(args: Sequence[str], cwd: Path, **kw: Any) -> subprocess.Popen[str]:
    """``roboaux worker ARGS`` as a subprocess, in its own session (so a test can kill its group)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("ROBOAUX_DB", None)
    return subprocess.Popen(
        [sys.executable, "-m", "roboaux_lab", "worker", *args],
        cwd=cwd,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        **kw,
    )


def wait_for(what: str, predicate: Callable[[], Any], timeout: float = 60.0, every: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
