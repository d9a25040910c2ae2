"""DDPG with robotic auxiliary losses for a pack of S members (spec sections 2-4).

One :meth:`PackAgent.update` is the released code's ``DDPG.train()`` followed by the target
update, for every member at once:

1. y = r + (1 - done) * gamma * Q'(s', mu'(s')) with the target networks;
2. critic loss mean (Q(s, a) - y)^2 + L2 and actor loss -mean Q(s, mu(s)), both on the
   pre-update parameters, each through the normaliser; one Adam step for each network;
3. (aux.update = separate) on the *updated* representations and the same batch, every aux term
   of every owner, weighted, normalised and combined; one step of a separate Adam over the
   representations (and predict heads);
4. soft target update theta' <- (1 - tau) theta' + tau theta.

With aux.update = joint, step 3 is instead added to the losses of step 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from roboaux_lab.agent.networks import (
    actor,
    critic,
    critic_head,
    init_actor,
    init_critic,
    kernel_keys,
    repr_keys,
    representation,
)
from roboaux_lab.config import Owner, RunConfig
from roboaux_lab.losses import AUX_LOSSES, NORMALISERS, AuxBatch, AuxLoss, HeadShape, Normaliser
from roboaux_lab.losses.combine import combine_aux
from roboaux_lab.stacked import Params

ADAM_BETAS = (0.9, 0.999)


@dataclass
class TrainBatch:
    """Normalised observations and stored data of one batch, all (S, B, ...)."""

    obs0: Tensor
    obs1: Tensor
    obsk: Tensor | None
    obsk1: Tensor | None
    act: Tensor
    actk: Tensor
    rew: Tensor
    rewk: Tensor
    done: Tensor
    mask: Tensor | None


def aux_owners(cfg: RunConfig) -> list[Owner]:
    """The representations the aux losses actually train."""
    if not cfg.aux.losses:
        return []
    apply = "both" if cfg.fidelity.legacy_ignore_apply_to else cfg.aux.apply_to
    owners: list[Owner] = ["actor", "critic"] if apply == "both" else [apply]
    if cfg.fidelity.legacy_actor_aux_bug:
        # The actor-side graph trains a shallow copy's renamed representation (spec 7.1).
        owners = [o for o in owners if o != "actor"]
    return owners


class PackAgent:
    def __init__(self, cfg: RunConfig, obs_dim: int, act_dim: int, gens: list[torch.Generator]) -> None:
        self.cfg = cfg
        d, net = cfg.ddpg, cfg.net
        self.actor = _leaves(init_actor(obs_dim, act_dim, net, gens))
        self.critic = _leaves(init_critic(obs_dim, act_dim, net, gens))
        self.actor_t = {k: v.detach().clone() for k, v in self.actor.items()}
        self.critic_t = {k: v.detach().clone() for k, v in self.critic.items()}
        self.losses: dict[str, AuxLoss] = {n: AUX_LOSSES.get(n)() for n in cfg.aux.losses}
        self.norm: Normaliser = NORMALISERS.get(cfg.norm.name)(cfg)
        self.owners = aux_owners(cfg)
        shape = HeadShape(net.width, act_dim, obs_dim, net.width, net.layer_norm)
        self.heads: dict[str, Params] = {}  # "<owner>/<loss>" -> head parameters
        for owner in self.owners:
            for name, loss in self.losses.items():
                head = loss.init_head(shape, gens)
                if head is not None:
                    self.heads[f"{owner}/{name}"] = _leaves(head)
        self.needs = set().union(*(lo.needs for lo in self.losses.values())) if self.losses else set()
        self.pairs = bool(self.needs & {"zk", "zk1"})
        # predict alone never reached g in the released code (spec 7.3)
        self.aux_trains_repr = any(lo.trains_representation for lo in self.losses.values()) or (
            not cfg.fidelity.legacy_predict_head_only)
        self._l2 = self._l2_coefficients()
        self._build_optimisers()
        self.aux_steps = 0

    # --- set-up -------------------------------------------------------------------------------

    def _l2_coefficients(self) -> dict[str, float]:
        c = self.cfg.ddpg.critic_l2
        coef = {k: c for k in kernel_keys(self.critic)}
        if self.cfg.fidelity.legacy_dup_l2:
            for k in repr_keys(self.critic):
                if k in coef:
                    coef[k] = 2 * c  # the representation's variables listed twice (spec 7.5)
        return coef

    def owner_params(self, owner: Owner) -> Params:
        return self.actor if owner == "actor" else self.critic

    def _aux_groups(self) -> list[dict[str, Any]]:
        d = self.cfg.ddpg
        lr = {"actor": d.actor_lr, "critic": d.actor_lr if self.cfg.fidelity.legacy_aux_lr_actor else d.critic_lr}
        groups = []
        for owner in self.owners:
            params = [self.owner_params(owner)[k] for k in repr_keys(self.owner_params(owner))]
            params = params if self.aux_trains_repr else []
            params += [t for key, h in self.heads.items() if key.startswith(owner) for t in h.values()]
            if params:
                groups.append({"params": params, "lr": lr[owner]})
        return groups

    def _build_optimisers(self) -> None:
        d, joint = self.cfg.ddpg, self.cfg.aux.update == "joint"
        head = {o: [t for key, h in self.heads.items() if key.startswith(o) for t in h.values()]
                for o in ("actor", "critic")}
        self.actor_vars = list(self.actor.values()) + (head["actor"] if joint else [])
        self.critic_vars = list(self.critic.values()) + (head["critic"] if joint else [])
        self.main_opt = _adam([{"params": self.actor_vars, "lr": d.actor_lr},
                               {"params": self.critic_vars, "lr": d.critic_lr}], d.adam_eps)
        groups = self._aux_groups() if not joint else []
        self.aux_vars = [t for g in groups for t in g["params"]]
        self.aux_opt = _adam(groups, d.adam_eps) if groups else None

    # --- the update ---------------------------------------------------------------------------

    def aux_terms(self, owner: Owner, b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses {"<owner>/<loss>": (S,)} on ``owner``'s current representation."""
        p = self.owner_params(owner)
        parts = [b.obs0] + [t for need, t in (("z1", b.obs1), ("zk", b.obsk), ("zk1", b.obsk1))
                            if need in self.needs and t is not None]
        z = representation(p, torch.cat(parts, 1) if len(parts) > 1 else parts[0])
        if not self.aux_trains_repr:
            z = z.detach()
        zs = dict(zip(["z0"] + [n for n in ("z1", "zk", "zk1") if n in self.needs],
                      z.split(b.obs0.shape[1], 1), strict=True))
        out = {}
        for name, loss in self.losses.items():
            x = AuxBatch(zs["z0"], zs.get("z1"), zs.get("zk"), zs.get("zk1"), b.act, b.actk, b.rew, b.rewk,
                         b.mask, b.obs1, self.heads.get(f"{owner}/{name}"))
            out[f"{owner}/{name}"] = loss(x, self.cfg.aux.lam)
        return out

    def calibrate(self, b: TrainBatch) -> None:
        """Initial-loss constants, measured once before the first update (spec section 3)."""
        with torch.no_grad():
            values = {k: v for o in self.owners for k, v in self.aux_terms(o, b).items()}
        self.norm.calibrate(values)

    def critic_l2(self) -> Tensor:
        total: Tensor | None = None
        for k, c in self._l2.items():
            term = self.critic[k].square().sum((1, 2)) * (0.5 * c)
            total = term if total is None else total + term
        assert total is not None
        return total

    def update(self, b: TrainBatch, record: bool = False, diagnose: bool = False) -> dict[str, Tensor]:
        """One train step for every member; returns (S,) statistics when ``record``."""
        cfg, stats = self.cfg, {}
        with torch.no_grad():
            q1 = critic(self.critic_t, b.obs1, actor(self.actor_t, b.obs1))
            y = b.rew + (1.0 - b.done) * cfg.ddpg.gamma * q1
        z_c = representation(self.critic, b.obs0)
        q = critic_head(self.critic, z_c, b.act)
        critic_raw = (q - y).square().mean(-1) + self.critic_l2()
        # the actor's gradient reaches the critic only through the action: reuse z_c
        actor_raw = -critic_head(self.critic, z_c, actor(self.actor, b.obs0)).mean(-1)
        critic_loss, actor_loss = self.norm.main(critic_raw), self.norm.main(actor_raw)
        joint_raw: dict[str, Tensor] = {}
        if cfg.aux.update == "joint" and self.owners:
            for owner in self.owners:
                raw = self.aux_terms(owner, b)
                joint_raw.update(raw)
                aux = combine_aux(raw, self.norm, cfg)
                if owner == "actor":
                    actor_loss = actor_loss + aux
                else:
                    critic_loss = critic_loss + aux
        g_c = self.norm.grads(list(torch.autograd.grad(critic_loss.sum(), self.critic_vars)))
        g_a = self.norm.grads(list(torch.autograd.grad(actor_loss.sum(), self.actor_vars)))
        for t, g in zip(self.critic_vars + self.actor_vars, g_c + g_a, strict=True):
            t.grad = g
        self._step(self.main_opt)
        if record:
            stats.update({"train/loss_critic": critic_raw.detach(), "train/loss_actor": actor_raw.detach(),
                          "train/q_mean": q.detach().mean(-1)})
            stats.update(_grad_stats("grads/critic", g_c))
            stats.update(_grad_stats("grads/actor", g_a))
            stats.update({f"aux/{k}": v.detach() for k, v in joint_raw.items()})
        if self.aux_opt is not None:
            stats.update(self._aux_step(b, record, diagnose, g_a, g_c))
        torch._foreach_lerp_(list(self.actor_t.values()), [t.detach() for t in self.actor.values()],
                             cfg.ddpg.tau)
        torch._foreach_lerp_(list(self.critic_t.values()), [t.detach() for t in self.critic.values()],
                             cfg.ddpg.tau)
        stats["finite"] = torch.isfinite(critic_raw) & torch.isfinite(actor_raw)
        return stats

    def _aux_step(self, b: TrainBatch, record: bool, diagnose: bool, g_a: list[Tensor],
                  g_c: list[Tensor]) -> dict[str, Tensor]:
        assert self.aux_opt is not None
        raw: dict[str, Tensor] = {}
        combined: dict[Owner, Tensor] = {}
        for owner in self.owners:
            terms = self.aux_terms(owner, b)
            raw.update(terms)
            combined[owner] = combine_aux(terms, self.norm, self.cfg)
        total = sum(combined.values(), torch.zeros(()))
        stats: dict[str, Tensor] = {}
        if diagnose:
            stats.update(self._diagnose(raw, g_a, g_c))
        grads = self.norm.grads(list(torch.autograd.grad(total.sum(), self.aux_vars)))
        for t, g in zip(self.aux_vars, grads, strict=True):
            t.grad = g
        self._step(self.aux_opt)
        if record:
            stats.update({f"aux/{k}": v.detach() for k, v in raw.items()})
            stats.update(_grad_stats("grads/aux", grads))
        return stats

    def _diagnose(self, raw: dict[str, Tensor], g_a: list[Tensor], g_c: list[Tensor]) -> dict[str, Tensor]:
        """Per aux term: the L2 norm of its gradient on its owner's g and the cosine with the RL
        gradient there (the thesis' open question of why joint losses fail)."""
        out: dict[str, Tensor] = {}
        rl = {"actor": dict(zip(self.actor_vars, g_a, strict=True)),
              "critic": dict(zip(self.critic_vars, g_c, strict=True))}
        for key, value in raw.items():
            owner: Owner = "actor" if key.startswith("actor/") else "critic"
            params = [self.owner_params(owner)[k] for k in repr_keys(self.owner_params(owner))]
            term = combine_aux({key: value}, self.norm, self.cfg)
            if self.norm.combine == "ratio":
                term = term / len(self.losses)  # its share of the owner's mean over tasks
            g = torch.autograd.grad(term.sum(), params, retain_graph=True, allow_unused=True)
            flat = _flat([torch.zeros_like(p) if gi is None else gi for p, gi in zip(params, g, strict=True)])
            ref = _flat([rl[owner][p] for p in params])
            norm = flat.norm(dim=1)
            out[f"grads/aux/{key}_l2"] = norm
            out[f"grads/aux/{key}_cos"] = (flat * ref).sum(1) / (norm * ref.norm(dim=1)).clamp(min=1e-30)
        return out

    def _step(self, opt: torch.optim.Optimizer) -> None:
        if self.cfg.fidelity.adam_tf_epsilon:
            # MpiAdam adds eps to sqrt(v); PyTorch adds it to sqrt(v_hat) = sqrt(v)/sqrt(1-b2^t).
            t = int(next(iter(opt.state.values()))["step"]) + 1 if opt.state else 1
            for g in opt.param_groups:
                g["eps"] = self.cfg.ddpg.adam_eps / math.sqrt(1 - ADAM_BETAS[1] ** t)
        opt.step()

    # --- persistence --------------------------------------------------------------------------

    def member_state(self, s: int) -> dict[str, Any]:
        """Everything of member s, sliced out of the stacked tensors."""
        def sl(p: Params) -> dict[str, Tensor]:
            return {k: v.detach()[s].clone() for k, v in p.items()}

        return {
            "actor": sl(self.actor), "critic": sl(self.critic), "actor_t": sl(self.actor_t),
            "critic_t": sl(self.critic_t), "heads": {k: sl(h) for k, h in self.heads.items()},
            "main_opt": _opt_slice(self.main_opt, s), "aux_opt": _opt_slice(self.aux_opt, s),
            "norm": _slice_tree(self.norm.state_dict(), s),
        }

    def load_member_states(self, states: list[dict[str, Any]]) -> None:
        with torch.no_grad():
            for name in ("actor", "critic", "actor_t", "critic_t"):
                for k, v in getattr(self, name).items():
                    v.copy_(torch.stack([st[name][k] for st in states]))
            for key, h in self.heads.items():
                for k, v in h.items():
                    v.copy_(torch.stack([st["heads"][key][k] for st in states]))
        _opt_load(self.main_opt, [st["main_opt"] for st in states])
        _opt_load(self.aux_opt, [st["aux_opt"] for st in states])
        self.norm.load_state_dict(_stack_tree([st["norm"] for st in states]))


def _leaves(p: Params) -> Params:
    return {k: v.requires_grad_(True) for k, v in p.items()}


def _adam(groups: list[dict[str, Any]], eps: float) -> torch.optim.Optimizer:
    # fused: one kernel for every tensor; Adam is elementwise, so the member axis stays separate
    return torch.optim.Adam(groups, betas=ADAM_BETAS, eps=eps, fused=True)


def _flat(ts: list[Tensor]) -> Tensor:
    return torch.cat([t.reshape(t.shape[0], -1) for t in ts], 1)


def _grad_stats(prefix: str, grads: list[Tensor]) -> dict[str, Tensor]:
    """mean |g| over the flat gradient (the code's grads/*, figure 8) and its L2 norm, per member."""
    flat = _flat(grads).detach()
    return {prefix: flat.abs().mean(1), f"{prefix}_l2": flat.norm(dim=1)}


def _opt_slice(opt: torch.optim.Optimizer | None, s: int) -> dict[str, Any] | None:
    if opt is None:
        return None
    sd = opt.state_dict()
    return {"state": {i: {k: (v[s].clone() if torch.is_tensor(v) and v.dim() > 0 else v)
                          for k, v in st.items()} for i, st in sd["state"].items()},
            "param_groups": sd["param_groups"]}


def _opt_load(opt: torch.optim.Optimizer | None, slices: list[dict[str, Any] | None]) -> None:
    if opt is None:
        return
    first = slices[0]
    assert first is not None
    state = {}
    for i, st in first["state"].items():
        state[i] = {k: (torch.stack([sl["state"][i][k] for sl in slices])  # type: ignore[index]
                        if torch.is_tensor(v) and v.dim() > 0 else v) for k, v in st.items()}
    opt.load_state_dict({"state": state, "param_groups": first["param_groups"]})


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
