"""The agent of a pack of S members: its parts, one update for all members, and persistence.

One :meth:`PackAgent.update` is the released code's ``DDPG.train()`` followed by the target
update, for every member at once (the steps: :mod:`roboaux_lab.agent.ddpg`). Which gradient path
computes each step is chosen here, once, from ``ddpg.backprop`` (:mod:`roboaux_lab.agent.gradients`).

A pack may be *mixed*: its members differ in what only the separate aux step reads
(:func:`roboaux_lab.config.packing.pack_key`). Members of one *arm* (equal configs but the seed)
are contiguous. All S share one main step: the banks, its Adam and its normaliser
(:func:`~roboaux_lab.config.packing.main_norm`, the same bits as each member's own on that step).
Each arm with aux losses is an :class:`~roboaux_lab.agent.groups.AuxGroup` over its rows
[start, stop): its own objective, heads, Adam and aux gradient path, on row views of the banks
(no copies); groups on the manual path that read the same blocks of the same owners run one
representation pass for all their members (:func:`~roboaux_lab.agent.groups.aux_passes`). A
member's curve and checkpoint are the ones it gets alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import nullcontext
from typing import Any

import torch
from torch import Tensor

from roboaux_lab.agent import diagnostics, fused, kernels
from roboaux_lab.agent.adam import one_launch
from roboaux_lab.agent.gradients import GradientPath, GradientPathError, MainResult, Step, describe
from roboaux_lab.agent.gradients.autograd import AutogradPath
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.agent.groups import (
    AuxGroup,
    Calibration,
    RowStats,
    arm_ranges,
    aux_passes,
    build_group,
    fresh_norm,
    measure,
)
from roboaux_lab.agent.parts import Objective, Optimisers, PackNets, TrainBatch
from roboaux_lab.config import Owner, RunConfig
from roboaux_lab.config.packing import pack_config, pack_key
from roboaux_lab.losses import Normaliser
from roboaux_lab.stacked import Params


class PackAgent:
    def __init__(
        self, cfgs: RunConfig | Sequence[RunConfig], obs_dim: int, act_dim: int, gens: list[torch.Generator]
    ) -> None:
        """``cfgs``: each member's config (one config: every member's)."""
        self.cfgs = [cfgs] * len(gens) if isinstance(cfgs, RunConfig) else list(cfgs)
        if len(self.cfgs) != len(gens):
            raise ValueError(f"{len(self.cfgs)} configs for {len(gens)} members")
        if len({pack_key(c) for c in self.cfgs}) != 1:
            raise ValueError("pack members differ in a field the shared main step reads (pack_key)")
        self.cfg = cfg = pack_config(self.cfgs[0])
        """What the shared main step reads (aux.update = joint: the whole config)."""
        self.members = len(gens)
        self.nets = PackNets(cfg, obs_dim, act_dim, gens)
        self.main_objective = Objective.of(cfg, self.nets.critic.params)
        self.nets.add_heads(self.main_objective.losses, self.main_objective.owners)  # joint only
        self.main_optim = Optimisers.of(cfg, self.nets, self.main_objective)
        self._choose_paths()

    def _choose_paths(self) -> None:
        cfg = self.cfg
        manual = cfg.ddpg.backprop == "manual"
        # Autograd runs the blocks' LN + ReLU as the fused C op where it can. As the manual path's
        # fallback it keeps the torch ops, so runs made before the op existed keep their bits.
        # Without LayerNorm there is nothing to fuse (and the job log says torch ops).
        op = fused.ln_relu if not manual and cfg.net.layer_norm and kernels.library() is not None else None
        self.arms = arm_ranges(self.cfgs)
        if manual:
            for c in [cfg, *(self.cfgs[a] for a, _ in self.arms)]:
                why = ManualPath.supports(c)
                if why is not None:
                    raise GradientPathError(f"ddpg.backprop = manual cannot train this config: {why}; "
                                            "set ddpg.backprop = autograd")  # fmt: skip
        parts = (cfg, self.nets, self.main_objective, self.main_optim)
        self.main_autograd = AutogradPath(*parts, fused=op)
        self.main_path: GradientPath = self.main_autograd
        self.reasons: dict[Step, str] = {}
        if manual:
            path = ManualPath(*parts)
            self.reasons = path.autograd_steps()
            if "main" not in self.reasons:
                self.main_path = path
        self.groups: list[AuxGroup] = []
        if cfg.aux.update != "joint":  # joint: the aux terms are in the main step
            for a, b in self.arms:
                group = build_group(self.cfgs[a], self.nets, a, b, op, manual)
                if group is not None:
                    self.groups.append(group)
        self.passes = aux_passes(self.groups)
        """The groups' aux steps as passes (shared where they can be; see update)."""
        self.gradients = self._summary()
        """Which path computes each step, for the job log (one line per distinct account)."""

    def group_of(self, s: int) -> AuxGroup | None:
        return next((g for g in self.groups if g.start <= s < g.stop), None)

    def gradients_of(self, s: int) -> str:
        """Which path computes each of member s's steps, e.g. "main step: manual (fused C
        kernels); aux step: autograd (torch ops; predict has no closed form)"."""
        g = self.group_of(s)
        if g is None:
            return describe(self.main_path, None, self.reasons, None)
        own_diag = g.path is not g.autograd and self.cfg.loop.diag_every_epoch
        diag = g.autograd if own_diag else None  # the diagnostics step's aux part (see update)
        return describe(self.main_path, g.path, {**self.reasons, **g.reasons}, diag) + self._shared_with(g)

    def _shared_with(self, g: AuxGroup) -> str:
        """The other arms whose aux step runs in g's representation pass (none alone): the bits
        are each member's alone, so only the job log and the speed show it."""
        i = next(k for k, x in enumerate(self.groups) if x is g)  # by identity: no field compares
        idx = next(idx for idx, _ in self.passes if i in idx)
        others = ["+".join(self.groups[j].cfg.aux.losses) for j in idx if j != i]
        return f"; aux pass shared with {', '.join(others)}" if others else ""

    def _summary(self) -> str:
        seen = dict.fromkeys(self.gradients_of(a) for a, _ in self.arms)
        return " | ".join(seen)

    # --- what the train loop reads ------------------------------------------------------------

    @property
    def actor(self) -> Params:
        return self.nets.actor.params

    @property
    def pairs(self) -> bool:
        """Whether a batch needs the second transitions (k, k + 1): some arm's losses read them."""
        return bool(self.main_objective.needs & {"zk", "zk1"}) or any(g.pairs for g in self.groups)

    def calibrations(self) -> list[Calibration]:
        """Each arm whose normaliser measures initial constants, before the first update (thesis
        section 3). An arm without aux terms still draws its batch, as it does alone."""
        out = []
        for a, b in self.arms:
            cfg, g = self.cfgs[a], self.group_of(a)
            if g is not None:
                norm, obj, grad = g.objective.norm, g.objective, g.autograd
            elif self.main_objective.owners:  # aux.update = joint
                norm, obj, grad = self.main_objective.norm, self.main_objective, self.main_autograd
            else:
                norm, obj, grad = fresh_norm(cfg), None, None
            if norm.needs_calibration:
                out.append(Calibration(a, b, cfg.norm.init_samples, measure(obj, grad)))
        return out

    # --- one arm's parts (what a pack of one arm exposes, as before mixed packs) --------------

    def _single(self) -> tuple[Objective, Optimisers, AutogradPath]:
        if len(self.arms) != 1:
            raise ValueError("a mixed pack has its parts per arm: read agent.groups")
        m = self.main_optim
        if not self.groups:
            return self.main_objective, m, self.main_autograd
        g = self.groups[0]
        optim = Optimisers(m.actor_sets, m.critic_sets, g.optim.aux_sets, m.main, g.optim.aux)
        return g.objective, optim, g.autograd

    @property
    def objective(self) -> Objective:
        return self._single()[0]

    @property
    def optim(self) -> Optimisers:
        return self._single()[1]

    @property
    def autograd(self) -> AutogradPath:
        return self._single()[2]

    @property
    def norm(self) -> Normaliser:
        return self.objective.norm

    def aux_terms(self, owner: Owner, b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses {"<owner>/<loss>": (S,)} on ``owner``'s current representation."""
        return self.autograd.aux_terms([owner], b)

    def calibrate(self, b: TrainBatch) -> None:
        """Initial-loss constants of a pack of one arm, measured on ``b``."""
        for c in self.calibrations():
            c.measure(b)

    # --- the update ---------------------------------------------------------------------------

    def update(self, b: TrainBatch, record: bool = False, diagnose: bool = False) -> list[RowStats]:
        """One train step for every member: the main step's statistics (every member), then each
        aux group's (its members); recorded ones when ``record``.

        ``diagnose`` adds each aux term's gradient norm and cosine with the RL gradient, which
        needs autograd's graph of every term: that step's aux part always runs on autograd.
        """
        main = self.main_path.main(b, record)
        stats = main.stats
        if record:
            m = self.main_optim
            stats.update(diagnostics.grad_stats("grads/critic", main.flat_critic, m.critic_sets))
            stats.update(diagnostics.grad_stats("grads/actor", main.flat_actor, m.actor_sets))
        out = [RowStats(0, self.members, stats)]
        # the groups' rows are disjoint: their Adam steps wait for the last group, then run as
        # one fused launch per (lr, eps) (the same bits as one launch each)
        with one_launch() if len(self.groups) > 1 else nullcontext():
            if diagnose:
                for g in self.groups:
                    gb = b.rows(g.start, g.stop, g.pairs)
                    rl = MainResult({}, [f[g.start : g.stop] for f in main.flat_actor],
                                    [f[g.start : g.stop] for f in main.flat_critic])  # fmt: skip
                    out.append(RowStats(g.start, g.stop, g.autograd.aux(gb, record, rl=rl)))
            else:
                out += self._aux(b, record)
        self.nets.soft_update(self.cfg.ddpg.tau)
        return out

    def _aux(self, b: TrainBatch, record: bool) -> list[RowStats]:
        """Each group's aux step, a pass at a time (groups that share run one representation
        pass over all their members); the groups' statistics in the groups' order."""
        stats: dict[int, dict[str, Tensor]] = {}
        for idx, step in self.passes:
            gs = [self.groups[i] for i in idx]
            batches = [b.rows(g.start, g.stop, g.pairs) for g in gs]
            got = step.run(batches, record) if step is not None else [gs[0].path.aux(batches[0], record)]
            stats.update(zip(idx, got, strict=True))
        return [RowStats(g.start, g.stop, stats[i]) for i, g in enumerate(self.groups)]

    # --- persistence --------------------------------------------------------------------------

    def _networks(self) -> dict[str, Params]:
        n = self.nets
        return {"actor": n.actor.params, "critic": n.critic.params, "actor_t": n.actor_t.params,
                "critic_t": n.critic_t.params}  # fmt: skip

    def member_state(self, s: int) -> dict[str, Any]:
        """Everything of member s, sliced out of the stacked tensors: the keys and values it
        saves alone, so a checkpoint resumes in a pack of any composition."""

        def sl(p: Params, row: int) -> dict[str, Tensor]:
            return {k: v.detach()[row].clone() for k, v in p.items()}

        g = self.group_of(s)
        main_opt = self.main_optim.main
        assert main_opt is not None
        if g is not None:
            heads, local = g.nets.heads, s - g.start
            norm = _slice_tree(g.objective.norm.state_dict(), local)
        else:
            heads, local = self.nets.heads, s  # aux.update = joint: on the pack's networks
            joint = bool(self.main_objective.owners)
            norm_state = (self.main_objective.norm if joint else fresh_norm(self.cfgs[s])).state_dict()
            norm = _slice_tree(norm_state, s)
        return {
            **{name: sl(p, s) for name, p in self._networks().items()},
            "heads": {k: sl(h.params, local) for k, h in heads.items()},
            "main_opt": main_opt.member_state(s),
            "aux_opt": g.optim.aux.member_state(local) if g is not None and g.optim.aux else None,
            "norm": norm,
        }

    def load_member_states(self, states: list[dict[str, Any]]) -> None:
        heads = [(0, self.members, self.nets)] if self.nets.heads else []
        heads += [(g.start, g.stop, g.nets) for g in self.groups if g.nets is not self.nets]
        with torch.no_grad():
            for name, p in self._networks().items():
                for k, v in p.items():
                    v.copy_(torch.stack([st[name][k] for st in states]))
            for a, b, nets in heads:
                for key, h in nets.heads.items():
                    for k, v in h.params.items():
                        v.copy_(torch.stack([st["heads"][key][k] for st in states[a:b]]))
        assert self.main_optim.main is not None
        self.main_optim.main.load_member_states([st["main_opt"] for st in states])
        if self.main_objective.owners:  # joint
            self.main_objective.norm.load_state_dict(_stack_tree([st["norm"] for st in states]))
        for g in self.groups:
            assert g.optim.aux is not None
            g.optim.aux.load_member_states([st["aux_opt"] for st in states[g.start : g.stop]])
            g.objective.norm.load_state_dict(_stack_tree([st["norm"] for st in states[g.start : g.stop]]))


def _slice_tree(obj: Any, s: int) -> Any:
    if isinstance(obj, dict):
        return {k: _slice_tree(v, s) for k, v in obj.items()}
    if torch.is_tensor(obj):
        return obj[s].clone()
    return obj


def _stack_tree(objs: list[Any]) -> Any:
    if isinstance(objs[0], dict):
        return {k: _stack_tree([o[k] for o in objs]) for k in objs[0]}
    if torch.is_tensor(objs[0]):
        return torch.stack(objs)
    return objs[0]
