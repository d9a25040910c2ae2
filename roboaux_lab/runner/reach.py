"""Job folders on shared storage: a runs folder every worker can write, where a claimed job's
folder is, and giving back a job whose recorded checkpoint this worker cannot reach.

The store records every checkpoint by its absolute path (``artifacts.path``, written by the worker
that trained it). A job that has one lives in that checkpoint's folder, whichever ``--runs-dir``
the resuming worker was given; a job without one gets ``runs_dir / hash[:16]``. A worker that
cannot see the recorded file (another mount point, a disk not shared) must not start the job over:
it releases the claim as ``interrupted`` (no retry counted) and leaves the job for a worker that can.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.config import RunConfig
from roboaux_lab.db import AttemptStateError, ClaimedJob, RunStore
from roboaux_lab.runner.errors import RunnerError
from roboaux_lab.runner.worker import Released
from roboaux_lab.train.job_dir import job_dir


def check_runs_dir(path: Path) -> Path:
    """The runs folder, absolute, created and writable, or one line saying why not."""
    path = Path(path).expanduser().absolute()
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".roboaux-write-test-{socket.gethostname()}-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise RunnerError(f"--runs-dir {path} is not writable: {e.strerror or e}; nothing claimed") from None
    return path


def job_folder(runs_dir: Path, claimed: ClaimedJob, cfg: RunConfig) -> Path:
    """The folder of the job's recorded checkpoint, else its folder under ``runs_dir``."""
    if claimed.checkpoint_path:
        return Path(claimed.checkpoint_path).parent
    return job_dir(runs_dir, cfg)


def unreachable(claimed: ClaimedJob) -> str | None:
    """Why this worker cannot resume the job (its recorded checkpoint is not there), or None."""
    if not claimed.checkpoint_path:
        return None
    path = Path(claimed.checkpoint_path)
    try:
        if path.is_file():
            return None
    except OSError:  # a stale NFS handle, a permission error on the way
        pass
    return (
        f"its checkpoint {path} (epoch {claimed.checkpoint_epoch}) is not reachable from "
        f"{socket.gethostname()}; left for a worker that can reach it"
    )


def release_unreachable(store: RunStore, claimed: Sequence[ClaimedJob], queue: Any) -> list[ClaimedJob]:
    """Release (as ``interrupted``) the claimed jobs whose checkpoint is out of reach; the rest."""
    keep = []
    for c in claimed:
        why = unreachable(c)
        if why is None:
            keep.append(c)
            continue
        try:  # told first: a pool must not see the job runnable before it knows to leave it
            queue.put(Released(c.attempt_id, c.job_hash, why))
        except Exception:  # progress is best effort; the store has the reason
            pass
        with contextlib.suppress(AttemptStateError):
            store.finish_attempt(c.attempt_id, "interrupted", error=f"released: {why}", token=c.lease_token)
    return keep
