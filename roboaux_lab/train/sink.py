"""The metrics-sink interface: the only way the trainer reports anything.

The trainer knows no store or runner. It trains a *pack* of members (member 0..S-1) and calls a
sink; the runner maps members to jobs, a test keeps everything in memory, and ``roboaux train``
without a store writes JSON lines. Values may be NaN or +-inf: a diverged run is a result.
"""

from __future__ import annotations

import json
import math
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


def _json_float(v: float) -> float | str:
    # JSON has no NaN/inf; keep them as strings that float() reads back exactly.
    return v if math.isfinite(v) else str(v)


@dataclass
class JsonlSink:
    """One JSON object per line; ``float(x)`` restores "nan", "inf" and "-inf"."""

    path: Path

    def _write(self, obj: dict[str, object]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as fh:
            fh.write(json.dumps(obj) + "\n")

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        values = {k: _json_float(float(v)) for k, v in metrics.items()}
        self._write({"type": "epoch", "member": member, "epoch": epoch, "metrics": values})

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        rets = [_json_float(float(r)) for r in returns]
        self._write(
            {
                "type": "episodes",
                "member": member,
                "epoch": epoch,
                "kind": kind,
                "returns": rets,
                "lengths": list(lengths),
            }
        )

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self._write({"type": "ended", "member": member, "state": state, "epoch": epoch, "reason": reason})

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self._write({"type": "checkpoint", "member": member, "epoch": epoch, "path": str(path)})
