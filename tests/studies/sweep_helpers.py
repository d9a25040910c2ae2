"""Writing small sweep files for tests: every field as an inline TOML value (tables and arrays of
tables inline too, which TOML allows), so one dict is one file."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from study_helpers import toml_value

GOOD_SWEEP: dict[str, Any] = {
    "name": "x",
    "envs": ["Pendulum-v1"],
    "seeds": [0, 1],
    "budget": "smoke",
    "trials": 4,
    "base": {"aux.losses": ["caus", "tc"]},
    "search": {
        "aux.weights.caus": {"type": "float", "low": 0.1, "high": 10.0, "log": True},
        "aux.lam": {"type": "float", "low": 1.0, "high": 100.0, "log": True},
        "net.width": {"type": "int", "low": 16, "high": 64, "step": 16},
        "norm.name": {"type": "categorical", "choices": ["clip", "continuous"]},
    },
    "enqueue": [{"label": "defaults"}],
}


def sweep_text(data: dict[str, Any]) -> str:
    return "\n".join(f"{k} = {toml_value(v)}" for k, v in data.items()) + "\n"


def good_sweep(**changes: Any) -> dict[str, Any]:
    """GOOD_SWEEP with top-level fields replaced (None drops a field)."""
    data = copy.deepcopy(GOOD_SWEEP) | changes
    return {k: v for k, v in data.items() if v is not None}


def write_sweep(folder: Path, data: dict[str, Any], name: str | None = None) -> Path:
    path = folder / f"{name or data.get('name', 'x')}.toml"
    path.write_text(sweep_text(data))
    return path
