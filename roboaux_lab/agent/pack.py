"""The agent of a pack of S members: its parts, one update for all members, and persistence.

One :meth:`PackAgent.update` is the released code's ``DDPG.train()`` followed by the target
update, for every member at once (the steps: :mod:`roboaux_lab.agent.ddpg`). Which gradient path
computes each step is chosen here, once, from ``ddpg.backprop`` (:mod:`roboaux_lab.agent.gradients`).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from roboaux_lab.agent import diagnostics, fused, kernels
from roboaux_lab.agent.gradients import GradientPath, GradientPathError, Step, describe
from roboaux_lab.agent.gradients.autograd import AutogradPath
from roboaux_lab.agent.gradients.manual import ManualPath
from roboaux_lab.agent.parts import Objective, Optimisers, PackNets, TrainBatch
from roboaux_lab.config import Owner, RunConfig
from roboaux_lab.losses import Normaliser
from roboaux_lab.stacked import Params


class PackAgent:
    def __init__(self, cfg: RunConfig, obs_dim: int, act_dim: int, gens: list[torch.Generator]) -> None:
        self.cfg = cfg
        self.nets = PackNets(cfg, obs_dim, act_dim, gens)
        self.objective = Objective.of(cfg, self.nets.critic.params)
        self.nets.add_heads(self.objective.losses, self.objective.owners)
        self.optim = Optimisers.of(cfg, self.nets, self.objective)
        self._choose_paths()

    def _choose_paths(self) -> None:
        cfg, parts = self.cfg, (self.cfg, self.nets, self.objective, self.optim)
        manual = cfg.ddpg.backprop == "manual"
        # Autograd runs the blocks' LN + ReLU as the fused C op where it can. As the manual path's
        # fallback it keeps the torch ops, so runs made before the op existed keep their bits.
        # Without LayerNorm there is nothing to fuse (and the job log says torch ops).
        op = fused.ln_relu if not manual and cfg.net.layer_norm and kernels.library() is not None else None
        self.autograd = AutogradPath(*parts, fused=op)
        self.main_path: GradientPath = self.autograd
        self.aux_path: GradientPath | None = self.autograd if self.optim.aux is not None else None
        self.reasons: dict[Step, str] = {}
        if manual:
            why = ManualPath.supports(cfg)
            if why is not None:
                raise GradientPathError(f"ddpg.backprop = manual cannot train this config: {why}; "
                                        "set ddpg.backprop = autograd")  # fmt: skip
            path = ManualPath(*parts)
            self.reasons = path.autograd_steps()
            if "main" not in self.reasons:
                self.main_path = path
            if self.aux_path is not None and "aux" not in self.reasons:
                self.aux_path = path
        own_diag = self.aux_path not in (None, self.autograd) and cfg.loop.diag_every_epoch
        diag = self.autograd if own_diag else None  # the diagnostics step's aux part (see update)
        self.gradients = describe(self.main_path, self.aux_path, self.reasons, diag)
        """Which path computes each step, for the job log."""

    # --- what the train loop reads ------------------------------------------------------------

    @property
    def actor(self) -> Params:
        return self.nets.actor.params

    @property
    def norm(self) -> Normaliser:
        return self.objective.norm

    @property
    def pairs(self) -> bool:
        """Whether a batch needs the second transitions (k, k + 1)."""
        return bool(self.objective.needs & {"zk", "zk1"})

    # --- the update ---------------------------------------------------------------------------

    def aux_terms(self, owner: Owner, b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses {"<owner>/<loss>": (S,)} on ``owner``'s current representation."""
        return self.autograd.aux_terms([owner], b)

    def calibrate(self, b: TrainBatch) -> None:
        """Initial-loss constants, measured once before the first update (thesis section 3)."""
        if not self.objective.owners:  # no aux loss: nothing to measure
            return
        with torch.no_grad():
            values = self.autograd.aux_terms(self.objective.owners, b)
        self.objective.norm.calibrate(values)

    def update(self, b: TrainBatch, record: bool = False, diagnose: bool = False) -> dict[str, Tensor]:
        """One train step for every member; returns (S,) statistics when ``record``.

        ``diagnose`` adds each aux term's gradient norm and cosine with the RL gradient, which
        needs autograd's graph of every term: that step's aux part always runs on autograd.
        """
        main = self.main_path.main(b, record)
        stats = main.stats
        if record:
            stats.update(diagnostics.grad_stats("grads/critic", main.flat_critic, self.optim.critic_sets))
            stats.update(diagnostics.grad_stats("grads/actor", main.flat_actor, self.optim.actor_sets))
        if self.aux_path is not None:
            if diagnose:
                stats.update(self.autograd.aux(b, record, rl=main))
            else:
                stats.update(self.aux_path.aux(b, record))
        self.nets.soft_update(self.cfg.ddpg.tau)
        return stats

    # --- persistence --------------------------------------------------------------------------

    def _networks(self) -> dict[str, Params]:
        n = self.nets
        return {"actor": n.actor.params, "critic": n.critic.params, "actor_t": n.actor_t.params,
                "critic_t": n.critic_t.params}  # fmt: skip

    def member_state(self, s: int) -> dict[str, Any]:
        """Everything of member s, sliced out of the stacked tensors."""

        def sl(p: Params) -> dict[str, Tensor]:
            return {k: v.detach()[s].clone() for k, v in p.items()}

        opt = self.optim
        return {
            **{name: sl(p) for name, p in self._networks().items()},
            "heads": {k: sl(h.params) for k, h in self.nets.heads.items()},
            "main_opt": opt.main.member_state(s),
            "aux_opt": opt.aux.member_state(s) if opt.aux else None,
            "norm": _slice_tree(self.objective.norm.state_dict(), s),
        }

    def load_member_states(self, states: list[dict[str, Any]]) -> None:
        with torch.no_grad():
            for name, p in self._networks().items():
                for k, v in p.items():
                    v.copy_(torch.stack([st[name][k] for st in states]))
            for key, h in self.nets.heads.items():
                for k, v in h.params.items():
                    v.copy_(torch.stack([st["heads"][key][k] for st in states]))
        self.optim.main.load_member_states([st["main_opt"] for st in states])
        if self.optim.aux is not None:
            self.optim.aux.load_member_states([st["aux_opt"] for st in states])
        self.objective.norm.load_state_dict(_stack_tree([st["norm"] for st in states]))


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
