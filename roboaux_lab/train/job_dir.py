"""Where a job's files live: its folder under the runs directory."""

from __future__ import annotations

from pathlib import Path

from roboaux_lab.config import RunConfig


def job_dir(runs_dir: Path, cfg: RunConfig) -> Path:
    """A job's folder: the first 16 hex digits of its config hash."""
    return runs_dir / cfg.config_hash()[:16]
