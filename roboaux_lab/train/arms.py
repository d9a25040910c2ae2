"""A mixed pack's members as the trainer holds them: checked, and each arm's members contiguous.

Members may differ in what only the separate aux step reads (:func:`roboaux_lab.config.pack_key`).
The agent wants each arm (configs equal but for the seed) on contiguous rows, so the trainer sorts
its members stably by their arm's first appearance and keeps the permutation: the sink, workdirs
and the result speak of the caller's member indices (:class:`CallerSink`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from roboaux_lab.config import RunConfig
from roboaux_lab.config.packing import arm_config, pack_config, pack_key
from roboaux_lab.train.errors import PackError
from roboaux_lab.train.sink import MemberState, MetricSink


def check_pack(cfgs: Sequence[RunConfig]) -> None:
    """PackError naming the first field the shared main step reads in which members differ."""
    if not cfgs:
        raise PackError("a pack needs at least one member")
    first = pack_key(cfgs[0])
    for s, c in enumerate(cfgs):
        if pack_key(c) == first:
            continue
        a, b = _fields(cfgs[0]), _fields(c)
        field = next(k for k in [*a, *b] if a.get(k) != b.get(k))
        raise PackError(f"pack member {s} differs from member 0 in {field} ({b.get(field)!r} vs "
                        f"{a.get(field)!r}), which the shared main step reads")  # fmt: skip


def _fields(cfg: RunConfig) -> dict[str, Any]:
    """What the pack key covers, by dotted field name (section.field), in schema order."""
    out: dict[str, Any] = {}
    for section, v in pack_config(cfg).to_dict().items():
        if isinstance(v, dict):
            out.update({f"{section}.{k}": x for k, x in v.items()})
        else:
            out[section] = v
    return out


def arm_order(cfgs: Sequence[RunConfig]) -> list[int]:
    """The caller's member indices in the trainer's order: stable, by their arm's first appearance."""
    first: dict[str, int] = {}
    arm = [first.setdefault(arm_config(c).canonical_json(), s) for s, c in enumerate(cfgs)]
    return sorted(range(len(cfgs)), key=lambda s: arm[s])


class CallerSink:
    """The trainer's member s reported as the caller's ``order[s]``."""

    def __init__(self, sink: MetricSink, order: list[int]) -> None:
        self.sink, self.order = sink, order

    def log_epoch(self, member: int, epoch: int, metrics: Mapping[str, float]) -> None:
        self.sink.log_epoch(self.order[member], epoch, metrics)

    def log_episodes(
        self, member: int, epoch: int, kind: str, returns: Sequence[float], lengths: Sequence[int]
    ) -> None:
        self.sink.log_episodes(self.order[member], epoch, kind, returns, lengths)

    def member_ended(self, member: int, state: MemberState, epoch: int, reason: str | None) -> None:
        self.sink.member_ended(self.order[member], state, epoch, reason)

    def checkpointed(self, member: int, epoch: int, path: Path) -> None:
        self.sink.checkpointed(self.order[member], epoch, path)


def to_caller(order: list[int], values: Sequence[Any]) -> list[Any]:
    """Per-member values in the trainer's order, back in the caller's."""
    out: list[Any] = [None] * len(order)
    for s, i in enumerate(order):
        out[i] = values[s]
    return out
