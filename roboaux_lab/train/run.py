"""``roboaux train``: one job or one pack of seeds, in the foreground, with a progress bar."""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from roboaux_lab.config import RunConfig, make_config
from roboaux_lab.train.loop import PackTrainer
from roboaux_lab.train.sink import JsonlSink, MemberState, MetricSink


def job_dir(runs_dir: Path, cfg: RunConfig) -> Path:
    """A job's folder: the first 16 hex digits of its config hash."""
    return runs_dir / cfg.config_hash()[:16]


class ProgressSink:
    """Forwards to another sink and moves one bar per member."""

    def __init__(self, inner: MetricSink, progress: Progress, tasks: list[Any]) -> None:
        self.inner, self.progress, self.tasks = inner, progress, tasks

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        self.inner.log_epoch(member, epoch, metrics)
        ret, sps = (
            metrics.get("rollout/return_history", float("nan")),
            metrics.get("perf/env_steps_per_s", 0.0),
        )
        self.progress.update(
            self.tasks[member], completed=epoch, info=f"return {ret:9.1f}  {sps:6.0f} steps/s"
        )

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        self.inner.log_episodes(member, epoch, kind, returns, lengths)

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.inner.member_ended(member, state, epoch, reason)
        if state == "diverged":
            self.progress.update(self.tasks[member], info=f"[red]diverged[/]: {reason}")

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self.inner.checkpointed(member, epoch, path)


class _FanOut:
    """Member i of the pack writes to sinks[i]."""

    def __init__(self, sinks: list[MetricSink]) -> None:
        self.sinks = sinks

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        self.sinks[member].log_epoch(0, epoch, metrics)

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        self.sinks[member].log_episodes(0, epoch, kind, returns, lengths)

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.sinks[member].member_ended(0, state, epoch, reason)

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self.sinks[member].checkpointed(0, epoch, path)


def train_command(
    *,
    seeds: list[int],
    budget: str,
    epochs: int | None,
    profile: str,
    overrides: dict[str, Any],
    out: Path | None,
    runs_dir: Path,
    fresh: bool,
    console: Console,
) -> None:
    cfgs = [
        make_config(profile=profile, budget=budget, epochs=epochs, overrides={**overrides, "seed": s})
        for s in seeds
    ]
    dirs = [job_dir(runs_dir, c) for c in cfgs]
    if fresh:
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
    if out is not None and len(cfgs) > 1:
        sinks: list[MetricSink] = [
            JsonlSink(out.with_name(f"{out.stem}-seed{c.seed}{out.suffix}")) for c in cfgs
        ]
    elif out is not None:
        sinks = [JsonlSink(out)]
    else:
        sinks = [JsonlSink(d / "metrics.jsonl") for d in dirs]
    trainer = PackTrainer(cfgs, _FanOut(sinks), dirs)  # bad env ids and checkpoints fail here
    cfg = cfgs[0]
    console.print(
        f"[bold]{cfg.env.id}[/] aux={','.join(cfg.aux.losses) or 'none'} apply={cfg.aux.apply_to} "
        f"norm={cfg.norm.name} profile={profile} budget={budget} epochs={cfg.loop.epochs} "
        f"seeds={seeds}"
    )
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("epochs"),
        TextColumn("{task.fields[info]}"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as progress:
        tasks = [
            progress.add_task(f"seed {c.seed}", total=c.loop.epochs, completed=trainer.epoch, info="")
            for c in cfgs
        ]
        trainer.sink = ProgressSink(trainer.sink, progress, tasks)
        result = trainer.run()
    for c, d, state, sink in zip(cfgs, dirs, result.states, sinks, strict=True):
        where = sink.path if isinstance(sink, JsonlSink) else d
        console.print(
            f"seed {c.seed}: [bold]{state}[/] after {result.last_epoch[0]} epochs; "
            f"metrics in {where}, checkpoint in {d}"
        )
