"""The arms of a mixed pack and the aux step each arm with aux losses runs on its own rows.

An *arm* is the members whose configs are equal but for the seed; they sit on contiguous rows
[start, stop) of the pack. The pack shares one main step (:mod:`roboaux_lab.agent.pack`); each
arm that trains something in a separate aux step is an :class:`AuxGroup`: its own objective,
heads, Adam and gradient path, on a row view of the pack's banks (:meth:`PackNets.rows`), so
its updates land in the pack's weights without a copy. Groups on the manual path whose aux
steps read the same blocks of the same owners run them as one pass (:func:`aux_passes`).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from roboaux_lab.agent.gradients import GradientPath, Step
from roboaux_lab.agent.gradients.autograd import AutogradPath
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.agent.gradients.shared import AuxStep, share_key
from roboaux_lab.agent.parts import Objective, Optimisers, PackNets, TrainBatch
from roboaux_lab.config import RunConfig
from roboaux_lab.config.packing import arm_config
from roboaux_lab.losses import NORMALISERS, Normaliser
from roboaux_lab.stacked import LnRelu


class RowStats(NamedTuple):
    """Statistics of members [start, stop), each (stop - start,)."""

    start: int
    stop: int
    stats: dict[str, Tensor]


class Calibration(NamedTuple):
    """One arm's initial-loss measurement: a batch of ``samples`` of its members [start, stop)."""

    start: int
    stop: int
    samples: int
    measure: Callable[[TrainBatch], None]


@dataclass
class AuxGroup:
    """One arm's separate aux step, over the pack's members [start, stop)."""

    cfg: RunConfig
    start: int
    stop: int
    nets: PackNets
    """The pack's networks (a group of every member) or a row view of them."""
    objective: Objective
    optim: Optimisers
    """Its aux Adam and sets; no main step (``main`` None)."""
    autograd: AutogradPath
    path: GradientPath
    reasons: dict[Step, str]
    """Why its aux step is not on the configured path."""

    @property
    def pairs(self) -> bool:
        return bool(self.objective.needs & {"zk", "zk1"})


def arm_ranges(cfgs: Sequence[RunConfig]) -> list[tuple[int, int]]:
    """[start, stop) of each arm, in order; an arm's members must be contiguous."""
    ranges: list[tuple[int, int]] = []
    arms: list[RunConfig] = []
    for s, c in enumerate(cfgs):
        arm = arm_config(c)
        if arms and arm == arms[-1]:
            ranges[-1] = (ranges[-1][0], s + 1)
            continue
        if arm in arms:
            raise ValueError(f"member {s} belongs to an earlier arm: an arm's members must be contiguous")
        arms.append(arm)
        ranges.append((s, s + 1))
    return ranges


def build_group(
    cfg: RunConfig, pack: PackNets, a: int, b: int, op: LnRelu | None, manual: bool
) -> AuxGroup | None:
    """The aux step of the arm ``cfg`` on members [a, b); None when it has nothing to train.
    Its path: manual where that computes the arm's aux step, else autograd (``op``: the fused
    LayerNorm op autograd runs, as for a pack of that arm alone)."""
    nets = pack if (a, b) == (0, pack.members) else pack.rows(a, b)
    objective = Objective.of(cfg, nets.critic.params)
    nets.add_heads(objective.losses, objective.owners)
    optim = Optimisers.of(cfg, nets, objective, main_step=False)
    if optim.aux is None:
        return None
    grad = AutogradPath(cfg, nets, objective, optim, fused=op)
    path: GradientPath = grad
    reasons: dict[Step, str] = {}
    if manual:
        hand = ManualPath(cfg, nets, objective, optim)
        reasons = hand.autograd_steps()
        if "aux" not in reasons:
            path = hand
    return AuxGroup(cfg, a, b, nets, objective, optim, grad, path, reasons)


def aux_passes(groups: Sequence[AuxGroup]) -> list[tuple[list[int], AuxStep | None]]:
    """The groups' aux steps as passes, in order of each pass's first group: the indices of groups
    that share one representation pass (manual, equal :func:`share_key`) with their
    :class:`AuxStep`; a group that cannot share on its own, with None (it runs its path's aux)."""
    parts: list[list[int]] = []
    manual: dict[int, ManualPath] = {}
    by_key: dict[Hashable, list[int]] = {}
    for i, g in enumerate(groups):
        key = share_key(g.path) if isinstance(g.path, ManualPath) else None
        if key is None:
            parts.append([i])
            continue
        manual[i] = g.path  # type: ignore[assignment]  # a ManualPath: checked above
        if key in by_key:
            by_key[key].append(i)
        else:
            parts.append(by_key.setdefault(key, [i]))
    return [(idx, AuxStep([manual[i] for i in idx]) if len(idx) > 1 else None) for idx in parts]


def fresh_norm(cfg: RunConfig) -> Normaliser:
    """The normaliser of an arm without aux terms: what it holds alone (nothing measured)."""
    legacy = cfg.fidelity.legacy_initial_norm_shared
    return NORMALISERS.get(cfg.norm.name)(cfg.norm, legacy_initial_norm_shared=legacy)


def measure(objective: Objective | None, grad: AutogradPath | None) -> Callable[[TrainBatch], None]:
    """Calibrates ``objective``'s normaliser on a batch of its arm's members (nothing to measure
    without aux terms: the batch is drawn all the same, as alone)."""

    def run(b: TrainBatch) -> None:
        if objective is None or grad is None or not objective.owners:
            return
        own = b.rows(0, b.obs0.shape[0], bool(objective.needs & {"zk", "zk1"}))  # as drawn alone
        with torch.no_grad():
            values = grad.aux_terms(objective.owners, own)
        objective.norm.calibrate(values)

    return run
