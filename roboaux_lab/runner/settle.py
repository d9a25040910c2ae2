"""How an attempt ends when its worker process did not end it: shared by the local pool
(:mod:`roboaux_lab.runner.pool`) and the long-lived worker (:mod:`roboaux_lab.runner.remote`).

- killed or crashed after training at least one epoch -> ``lost`` (resumes from its checkpoint);
- killed or crashed before finishing an epoch -> ``failed`` (a counted retry, so a job that kills
  its worker at once cannot loop forever);
- while its parent was stopping (Ctrl-C, SIGTERM) -> ``interrupted``.
"""

from __future__ import annotations

import datetime as dt
import signal

from roboaux_lab.db import AttemptStateError, RunStore


def settle_exit(store: RunStore, attempt_id: int, code: int, stopping: bool) -> tuple[str, str] | None:
    """End a still-running attempt whose worker process exited with ``code``.

    Returns:
        (state, error) it was given, or None if it had already ended.
    """
    record = store.get_attempt(attempt_id)
    if record is None or record.state != "running":
        return None
    last = store.last_epoch(attempt_id)
    start = record.resumed_from_epoch or 0
    how = describe_exit(code)
    if stopping:
        state, error = "interrupted", f"interrupted: the worker process {how}"
    elif last is not None and last > start:
        state = "lost"
        error = f"lost: the worker process {how} after epoch {last}; resumes from its checkpoint"
    else:
        hint = " (out of memory?)" if code == -signal.SIGKILL else ""
        state, error = "failed", f"the worker process {how}{hint} before finishing an epoch"
    try:
        store.finish_attempt(attempt_id, state, error=error)
    except AttemptStateError:
        return None
    return state, error


def process_gone(pid: int, started_at: dt.datetime | None) -> bool:
    """Whether the process that claimed an attempt at ``started_at`` has ended (zombies count as ended)."""
    import psutil

    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return True
        return started_at is not None and proc.create_time() > started_at.timestamp() + 1.0
    except psutil.NoSuchProcess:
        return True
    except psutil.AccessDenied:
        return False


def describe_exit(code: int) -> str:
    """ "was killed by SIGKILL", "exited with code 1"."""
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"
