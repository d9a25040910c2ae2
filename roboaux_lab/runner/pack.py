"""Training one claimed pack inside a worker process, with every result recorded in the store.

Each member keeps its own attempt: its metrics, episodes, checkpoints (artifacts) and final state
go to that attempt, so a diverged member ends as ``diverged`` while the rest of its pack goes on.

Resume: a member's real resume point is the checkpoint in its job folder, if that checkpoint is of
its config and not ahead of what the store holds (``ClaimedJob.resumed_from_epoch``); otherwise
the member starts over (its checkpoint and replay are deleted, its log is kept).
:meth:`RunStore.set_resumed_from` then drops the stored epochs it will recompute, so the stored
curve has every epoch exactly once. Members whose checkpoints are at different epochs (a pack that
grew by a new seed) train as separate groups, one after another, in this process.

How an attempt ends: succeeded or diverged (from the trainer); interrupted (Ctrl-C, SIGTERM, or
the store says another worker took over; at the next epoch boundary for ``roboaux worker``'s
SIGTERM and --stop-after); pruned (its job's stop was requested in the store: at the next epoch
boundary; its pack mates end interrupted and are claimed again without it); failed with the
traceback (any other exception; the store retries it a bounded number of times). A process killed
outright is settled by whoever started it (the pool, or ``roboaux worker``). Every write of an
attempt carries its claim's lease token, so a worker whose lease was lost writes nothing more.
"""

from __future__ import annotations

import datetime as dt
import faulthandler
import math
import os
import shutil
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.db import AttemptStateError, ClaimedJob, RunStore
from roboaux_lab.runner.beat import Heartbeat
from roboaux_lab.runner.prune import prune_replay
from roboaux_lab.runner.reach import job_folder
from roboaux_lab.runner.worker import (
    Ended,
    EpochDone,
    Started,
    StopFlag,
    Terminated,
    WorkerTask,
    ignore_stop_signals,
)
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.loop import PackTrainer
from roboaux_lab.train.sink import MemberState


class JobLog:
    """Appends timestamped lines to a job folder's log.txt."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)

    def write(self, line: str) -> None:
        stamp = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        with self.path.open("a") as fh:
            fh.write(f"{stamp} {line}\n")


class PackRun:
    def __init__(self, task: WorkerTask, store: RunStore, claimed: Sequence[ClaimedJob], queue: Any) -> None:
        self.task, self.store, self.claimed, self.queue = task, store, list(claimed), queue
        self.cfgs = [c.config() for c in self.claimed]
        runs_dir = Path(task.runs_dir)
        self.dirs = [job_folder(runs_dir, c, cfg) for c, cfg in zip(self.claimed, self.cfgs, strict=True)]
        self.logs = [JobLog(d / "log.txt") for d in self.dirs]
        self.open: dict[int, int] = {c.attempt_id: i for i, c in enumerate(self.claimed)}
        """attempt id -> member index, for attempts not yet ended."""
        self.stop_requested = False
        """The store says another worker took over (a lost lease): stop at the epoch boundary."""
        self.stop_reason: str | None = None
        self.pruned: set[int] = set()
        """Members whose job's stop was requested in the store (they end ``pruned``)."""
        self.tokens = {c.attempt_id: c.lease_token for c in self.claimed if c.lease_token}
        self.heartbeat = Heartbeat(store, lambda: list(self.open), task.heartbeat_s, self._gone, self.tokens)

    # --- the whole run ------------------------------------------------------------------------

    def run(self) -> None:
        if self.task.redirect_output:
            self._redirect_output()
        self.heartbeat.start()
        try:
            for i, c in enumerate(self.claimed):
                if self.cfgs[i].config_hash() != c.job_hash:
                    raise RuntimeError(
                        f"job {c.job_hash[:16]}: its stored config does not rebuild to its hash"
                    )
            for epoch, members in self._groups():
                if self._stop_now():  # asked to stop before this group started: it waits, untouched
                    for i in members:
                        self.finish(i, *self._stopped_as(i))
                    continue
                self._train(members, epoch)
        except (KeyboardInterrupt, Terminated) as e:
            ignore_stop_signals()
            self._finish_open(
                "interrupted",
                "interrupted by SIGTERM" if isinstance(e, Terminated) else "interrupted by Ctrl-C",
            )
        except AttemptStateError as e:
            ignore_stop_signals()
            self._finish_open("interrupted", f"stopped: {e}")
        except Exception as e:
            ignore_stop_signals()
            message = f"{type(e).__name__}: {e}".splitlines()[0]
            self._finish_open("failed", message, traceback.format_exc())
        finally:
            self.heartbeat.stop()

    def _redirect_output(self) -> None:
        """C-level output (MuJoCo, a segfault's traceback) goes to the lead job's log, not the terminal."""
        sys.stdout.flush()
        sys.stderr.flush()
        fd = os.open(self.logs[0].path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        faulthandler.enable(file=sys.stderr)

    def _groups(self) -> list[tuple[int | None, list[int]]]:
        """Members by their real resume epoch (None: from scratch), most advanced first."""
        groups: dict[int | None, list[int]] = {}
        for i, c in enumerate(self.claimed):
            epoch = self._resume_epoch(i)
            if epoch is None:
                self._wipe(i)
            self.store.set_resumed_from(c.attempt_id, epoch, token=c.lease_token)
            groups.setdefault(epoch, []).append(i)
        return sorted(groups.items(), key=lambda kv: -1 if kv[0] is None else kv[0], reverse=True)

    def _resume_epoch(self, i: int) -> int | None:
        c, d, log = self.claimed[i], self.dirs[i], self.logs[i]
        if not ckpt.has_checkpoint(d):
            return None
        try:
            state = ckpt.load_member(d)
        except ckpt.CheckpointError as e:
            log.write(f"attempt {c.attempt_no}: cannot resume ({e}); starting over")
            return None
        epoch = int(state["epoch"])
        if state.get("config") != self.cfgs[i].canonical_json():
            log.write(f"attempt {c.attempt_no}: the checkpoint in {d} is of another config; starting over")
            return None
        if c.resumed_from_epoch is None or epoch > c.resumed_from_epoch:
            log.write(
                f"attempt {c.attempt_no}: the checkpoint (epoch {epoch}) is ahead of the store "
                f"(epoch {c.resumed_from_epoch}); starting over"
            )
            return None
        return epoch

    def _wipe(self, i: int) -> None:
        d = self.dirs[i]
        shutil.rmtree(d / "replay", ignore_errors=True)
        for name in (ckpt.CKPT, ckpt.CKPT.replace(".pt", ".tmp")):
            (d / name).unlink(missing_ok=True)

    def _train(self, members: list[int], epoch: int | None) -> None:
        cfgs, dirs = [self.cfgs[i] for i in members], [self.dirs[i] for i in members]
        sink = StoreSink(self, members)
        try:
            trainer = PackTrainer(cfgs, sink, dirs)
        except ckpt.CheckpointError as e:
            if epoch is None:
                raise
            for i in members:
                self.logs[i].write(f"cannot resume ({e}); starting over")
                self._wipe(i)
                c = self.claimed[i]
                self.store.set_resumed_from(c.attempt_id, None, token=c.lease_token)
            trainer = PackTrainer(cfgs, sink, dirs)
        # which gradient path computed each step: the paths agree to rounding, not bit for bit
        for m, i in enumerate(members):
            ops = trainer.gradients_of(m)
            c = self.claimed[i]
            how = f"resumes after epoch {trainer.epoch}" if trainer.epoch else "starts from scratch"
            worker = self.task.label or f"w{self.task.slot}"
            self.logs[i].write(
                f"attempt {c.attempt_no} (attempt id {c.attempt_id}, worker {worker}, "
                f"pid {os.getpid()}) {how}; pack of {len(members)}; {ops}"
            )
            self.send(Started(c.attempt_id, trainer.epoch))
        result = trainer.run(should_stop=lambda: self._should_stop(members))
        for m, state in enumerate(result.states):
            if state == "interrupted" and self.claimed[members[m]].attempt_id in self.open:
                self.finish(members[m], *self._stopped_as(members[m], trainer.epoch))

    # --- stopping at an epoch boundary --------------------------------------------------------

    def _stop_now(self) -> bool:
        """A stop that holds for the whole process: a lost lease, SIGTERM, --stop-after."""
        if self.stop_requested:
            self.stop_reason = self.stop_reason or "stopped: another worker took over a pack member"
        elif StopFlag.requested:
            self.stop_reason = "interrupted by SIGTERM at an epoch boundary; resumes from its checkpoint"
        elif self.task.stop_at is not None and time.time() >= self.task.stop_at:
            self.stop_reason = "interrupted: --stop-after reached; resumes from its checkpoint"
        return self.stop_reason is not None

    def _should_stop(self, members: list[int]) -> bool:
        """After each epoch: stop for the whole process, or for jobs whose stop was requested in
        the store (their members end pruned; their pack mates interrupted, to resume without them)."""
        if self._stop_now():
            return True
        hashes = {self.claimed[i].job_hash: i for i in members if self.claimed[i].attempt_id in self.open}
        asked = self.store.stop_requests(list(hashes)) if hashes else set()
        self.pruned.update(hashes[h] for h in asked)
        return bool(asked)

    def _stopped_as(self, i: int, epoch: int | None = None) -> tuple[str, str]:
        """(state, reason) of a member stopped before its last epoch."""
        if i in self.pruned:
            after = f" after epoch {epoch}" if epoch else ""
            return "pruned", f"pruned: its stop was requested; stopped{after} (resumable once cleared)"
        if self.stop_reason is not None:
            return "interrupted", self.stop_reason
        return "interrupted", "interrupted: a pack mate was pruned; resumes from its checkpoint"

    # --- recording ----------------------------------------------------------------------------

    def send(self, msg: object) -> None:
        try:
            self.queue.put(msg)
        except Exception:  # progress is best effort; the store is the record
            pass

    def finish(self, i: int, state: str, error: str | None = None, tb: str | None = None) -> None:
        c = self.claimed[i]
        self.open.pop(c.attempt_id, None)
        try:
            self.store.finish_attempt(c.attempt_id, state, error=error, traceback=tb, token=c.lease_token)
        except AttemptStateError:
            self.logs[i].write(f"attempt {c.attempt_no} had already ended; not marked {state}")
            return
        self.logs[i].write(f"attempt {c.attempt_no} {state}" + (f": {error}" if error else ""))
        if tb:
            self.logs[i].write(tb.rstrip())
        self.send(Ended(c.attempt_id, state, error))
        if state == "succeeded" and self.task.prune:
            freed = prune_replay(self.dirs[i])
            self.logs[i].write(f"pruned the replay ({freed / 2**20:.1f} MiB)")

    def _finish_open(self, state: str, error: str, tb: str | None = None) -> None:
        for i in sorted(self.open.values()):
            try:
                self.finish(i, state, error, tb)
            except Exception as e:  # the store itself may be what failed
                self.logs[i].write(f"could not record {state}: {type(e).__name__}: {e}")

    def _gone(self, ids: list[int]) -> None:
        if any(i in self.open for i in ids):
            self.stop_requested = True


class StoreSink:
    """The trainer's MetricSink for one group: member m is claimed job ``members[m]``."""

    def __init__(self, run: PackRun, members: list[int]) -> None:
        self.run, self.members = run, members

    def _attempt(self, member: int) -> tuple[int, int, str | None]:
        i = self.members[member]
        c = self.run.claimed[i]
        return i, c.attempt_id, c.lease_token

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        i, att, token = self._attempt(member)
        self.run.store.log_epoch(att, epoch, metrics, token=token)
        ret = float(metrics.get("rollout/return_history", math.nan))
        sps = float(metrics.get("perf/env_steps_per_s", math.nan))
        total = self.run.cfgs[i].loop.epochs
        self.run.logs[i].write(f"epoch {epoch}/{total}: return_history {ret:.2f}, {sps:.0f} env steps/s")
        self.run.send(EpochDone(att, epoch, ret, sps))

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        _, att, token = self._attempt(member)
        self.run.store.log_episodes(att, epoch, kind, returns, lengths, token=token)

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.run.finish(self.members[member], state, reason)

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        _, att, token = self._attempt(member)
        self.run.store.add_artifact(att, "checkpoint", path, epoch, token=token)
