"""The metrics-sink interface: the only way the trainer reports anything.

The trainer knows no store or runner. It trains a *pack* of members (member 0..S-1) and calls a
sink; the runner maps members to jobs and attempts in the store, a test keeps everything in
memory. Values may be NaN or +-inf: a diverged run is a result.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

MemberState = Literal["succeeded", "diverged"]


class MetricSink(Protocol):
    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        """All metrics of one finished epoch (1-based) of one member, in one call."""

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        """Raw episodes of ``kind`` ("eval") finished during ``epoch``."""

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        """A member finished (after its last epoch) or diverged (frozen at ``epoch``)."""

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        """A checkpoint of ``member`` after ``epoch`` was written atomically at ``path``."""


@dataclass
class MemorySink:
    """Keeps everything in lists; for tests and notebooks."""

    epochs: list[tuple[int, int, dict[str, float]]] = field(default_factory=list)
    episodes: list[tuple[int, int, str, list[float], list[int]]] = field(default_factory=list)
    ended: list[tuple[int, str, int, str | None]] = field(default_factory=list)
    checkpoints: list[tuple[int, int, Path]] = field(default_factory=list)

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        self.epochs.append((member, epoch, dict(metrics)))

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        self.episodes.append((member, epoch, kind, list(returns), list(lengths)))

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.ended.append((member, state, epoch, reason))

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self.checkpoints.append((member, epoch, path))

    def curve(self, member: int, key: str) -> list[float]:
        return [m[key] for mem, _, m in self.epochs if mem == member and key in m]
