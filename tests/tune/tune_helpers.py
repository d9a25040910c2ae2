"""Sweeps and synthetic curves for the tuner tests.

The curves are functions of the config, so each test computes what the tuner should find from
the same function (nothing hard-coded): a trial's return rises with its epoch at a rate that peaks
at lambda = 10**1.5 and falls away on a log scale; the no-aux baseline learns at a fixed rate.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sweep_helpers import write_sweep

from roboaux_lab.config import RunConfig
from roboaux_lab.studies.sweep import SweepSpec, load_sweep

EPOCHS = 6
LAM = {"type": "float", "low": 1.0, "high": 1000.0, "log": True}


def sweep(folder: Path, **fields: Any) -> SweepSpec:
    """A one-env sweep on Pendulum at the smoke budget with EPOCHS epochs (the fake trains nothing)."""
    data: dict[str, Any] = {
        "name": "s",
        "envs": ["Pendulum-v1"],
        "seeds": [0, 1],
        "budget": "smoke",
        "trials": 4,
        "base": {"aux.losses": ["caus"], "loop.epochs": EPOCHS},
        "search": {"aux.lam": LAM},
        "pruner": "none",
        "sampler": {"name": "tpe", "seed": 3, "n_startup_trials": 2},
    } | fields
    return load_sweep(write_sweep(folder, {k: v for k, v in data.items() if v is not None}))


def rate(cfg: RunConfig) -> float:
    if not cfg.aux.losses:
        return 10.0  # the no-aux baseline
    return 20.0 - 8.0 * abs(math.log10(cfg.aux.lam) - 1.5) + 0.01 * cfg.net.width


def curve(cfg: RunConfig, epoch: int) -> float:
    """Return at ``epoch`` (from 1): NaN in the first (no episode has ended yet), then rising."""
    if epoch <= 1:
        return math.nan
    env = 1.0 if cfg.env.id == "Pendulum-v1" else 3.0
    return env * rate(cfg) * epoch + cfg.seed


def final(cfg: RunConfig) -> float:
    return curve(cfg, cfg.loop.epochs)
