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
the store says another worker took over); failed with the traceback (any other exception; the
store retries it a bounded number of times). A process killed outright is settled by the
coordinator.
"""

from __future__ import annotations

import datetime as dt
import faulthandler
import math
import os
import shutil
import sys
import threading
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.db import AttemptStateError, ClaimedJob, RunStore
from roboaux_lab.runner.prune import prune_replay
from roboaux_lab.runner.worker import Ended, EpochDone, Started, Terminated, WorkerTask, ignore_stop_signals
from roboaux_lab.train import checkpoint as ckpt
from roboaux_lab.train.job_dir import job_dir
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


class Heartbeat:
    """A daemon thread stamping the running attempts every ``interval`` seconds."""

    def __init__(
        self,
        store: RunStore,
        ids: Callable[[], list[int]],
        interval: float,
        on_gone: Callable[[list[int]], None],
    ) -> None:
        self.store, self.ids, self.interval, self.on_gone = store, ids, interval, on_gone
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            ids = self.ids()
            try:
                gone = self.store.heartbeat(ids) if ids else []
            except Exception:  # a busy database: the next beat tries again
                continue
            if gone:
                self.on_gone(gone)


class PackRun:
    def __init__(self, task: WorkerTask, store: RunStore, claimed: Sequence[ClaimedJob], queue: Any) -> None:
        self.task, self.store, self.claimed, self.queue = task, store, list(claimed), queue
        self.cfgs = [c.config() for c in self.claimed]
        runs_dir = Path(task.runs_dir)
        self.dirs = [job_dir(runs_dir, cfg) for cfg in self.cfgs]
        self.logs = [JobLog(d / "log.txt") for d in self.dirs]
        self.open: dict[int, int] = {c.attempt_id: i for i, c in enumerate(self.claimed)}
        """attempt id -> member index, for attempts not yet ended."""
        self.stop_requested = False
        self.heartbeat = Heartbeat(store, lambda: list(self.open), task.heartbeat_s, self._gone)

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
            self.store.set_resumed_from(c.attempt_id, epoch)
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
                self.store.set_resumed_from(self.claimed[i].attempt_id, None)
            trainer = PackTrainer(cfgs, sink, dirs)
        # which gradient path computed each step: the paths agree to rounding, not bit for bit
        for m, i in enumerate(members):
            ops = trainer.gradients_of(m)
            c = self.claimed[i]
            how = f"resumes after epoch {trainer.epoch}" if trainer.epoch else "starts from scratch"
            self.logs[i].write(
                f"attempt {c.attempt_no} (attempt id {c.attempt_id}, worker w{self.task.slot}, "
                f"pid {os.getpid()}) {how}; pack of {len(members)}; {ops}"
            )
            self.send(Started(c.attempt_id, trainer.epoch))
        result = trainer.run(should_stop=lambda: self.stop_requested)
        for m, state in enumerate(result.states):
            if state == "interrupted" and self.claimed[members[m]].attempt_id in self.open:
                self.finish(members[m], "interrupted", "stopped: another worker took over a pack member")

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
            self.store.finish_attempt(c.attempt_id, state, error=error, traceback=tb)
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

    def _attempt(self, member: int) -> tuple[int, int]:
        i = self.members[member]
        return i, self.run.claimed[i].attempt_id

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        i, att = self._attempt(member)
        self.run.store.log_epoch(att, epoch, metrics)
        ret = float(metrics.get("rollout/return_history", math.nan))
        sps = float(metrics.get("perf/env_steps_per_s", math.nan))
        total = self.run.cfgs[i].loop.epochs
        self.run.logs[i].write(f"epoch {epoch}/{total}: return_history {ret:.2f}, {sps:.0f} env steps/s")
        self.run.send(EpochDone(att, epoch, ret, sps))

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        self.run.store.log_episodes(self._attempt(member)[1], epoch, kind, returns, lengths)

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.run.finish(self.members[member], state, reason)

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self.run.store.add_artifact(self._attempt(member)[1], "checkpoint", path, epoch)
