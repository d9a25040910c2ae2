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

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from roboaux_lab.agent import fused, kernels
from roboaux_lab.agent.adam import StackedAdam
from roboaux_lab.agent.manual import ManualStep, grad_stats, health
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
from roboaux_lab.stacked import FlatParams, LnRelu, Params, flat_views, flat_width, fused_blocks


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
    obs_all: Tensor | None = None
    """obs0, obs1[, obsk, obsk1] side by side on the batch axis (they are its views)."""


HEAD_SEED_OFFSET = 7_919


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


class Net:
    """One network's parameters as two flat buffers: the representation g and the rest."""

    def __init__(
        self,
        params: Params,
        requires_grad: bool = True,
        repr_buf: Tensor | None = None,
        head_buf: Tensor | None = None,
    ) -> None:
        self.repr = FlatParams(_repr_part(params), requires_grad, repr_buf)
        self.head = FlatParams(_head_part(params), requires_grad, head_buf)
        self.params: Params = {**self.repr.params, **self.head.params}

    @property
    def parts(self) -> list[FlatParams]:
        return [self.repr, self.head]

    def lerp_(self, source: Net, tau: float) -> None:
        """theta' <- (1 - tau) theta' + tau theta, one kernel per buffer."""
        with torch.no_grad():
            for mine, theirs in zip(self.parts, source.parts, strict=True):
                mine.flat.lerp_(theirs.flat, tau)


def _repr_part(p: Params) -> Params:
    return {k: v for k, v in p.items() if k.startswith("repr.")}


def _head_part(p: Params) -> Params:
    return {k: v for k, v in p.items() if not k.startswith("repr.")}


class PackAgent:
    def __init__(self, cfg: RunConfig, obs_dim: int, act_dim: int, gens: list[torch.Generator]) -> None:
        self.cfg = cfg
        net = cfg.net
        a0, c0 = init_actor(obs_dim, act_dim, net, gens), init_critic(obs_dim, act_dim, net, gens)
        s = len(gens)
        # Banks: the four representations side by side as [actor', actor, critic, critic'], so
        # one stacked pass runs all four (targets on s', online on s) and the online pair is one
        # block for the aux step; each head next to its target ([actor', actor], [critic, critic']).
        self.repr_bank = torch.zeros(4, s, flat_width(_repr_part(a0)))
        self.actor_bank = torch.zeros(2, s, flat_width(_head_part(a0)))
        self.critic_bank = torch.zeros(2, s, flat_width(_head_part(c0)))
        rb, ab, cb = self.repr_bank, self.actor_bank, self.critic_bank
        self.actor_net = Net(a0, True, rb[1], ab[1])
        self.critic_net = Net(c0, True, rb[2], cb[0])
        self.actor_t_net = Net(a0, False, rb[0], ab[0])
        self.critic_t_net = Net(c0, False, rb[3], cb[1])
        self.actor, self.critic = self.actor_net.params, self.critic_net.params
        self.actor_t, self.critic_t = self.actor_t_net.params, self.critic_t_net.params
        self.losses: dict[str, AuxLoss] = {n: AUX_LOSSES.get(n)() for n in cfg.aux.losses}
        self.norm: Normaliser = NORMALISERS.get(cfg.norm.name)(
            cfg.norm, legacy_initial_norm_shared=cfg.fidelity.legacy_initial_norm_shared
        )
        self.owners = aux_owners(cfg)
        shape = HeadShape(net.width, act_dim, obs_dim, net.width, net.layer_norm)
        self.head_nets: dict[str, FlatParams] = {}  # "<owner>/<loss>" -> head parameters
        # Heads draw from generators of their own, so that arms with one seed share the actor's and
        # critic's initialisation and every later noise draw (common random numbers across arms).
        head_gens = [torch.Generator().manual_seed(g.initial_seed() + HEAD_SEED_OFFSET) for g in gens]
        for owner in self.owners:
            for name, loss in self.losses.items():
                head = loss.init_head(shape, head_gens)
                if head is not None:
                    self.head_nets[f"{owner}/{name}"] = FlatParams(head)
        self.heads: dict[str, Params] = {k: h.params for k, h in self.head_nets.items()}
        self.needs = set().union(*(lo.needs for lo in self.losses.values())) if self.losses else set()
        self.pairs = bool(self.needs & {"zk", "zk1"})
        # predict alone never reached g in the released code (spec 7.3)
        self.aux_trains_repr = any(lo.trains_representation for lo in self.losses.values()) or (
            not cfg.fidelity.legacy_predict_head_only
        )
        self._l2 = self._l2_coefficients()
        self._build_optimisers()
        manual = cfg.ddpg.backprop == "manual"
        self.manual_main = manual and not (cfg.aux.update == "joint" and self.owners)
        self.manual_aux = (
            manual
            and self.aux_opt is not None
            and self.aux_trains_repr
            and not self.head_nets
            and all(hasattr(lo, "grad") for lo in self.losses.values())
        )
        self.manual = ManualStep(self)
        # autograd runs the blocks' LN + ReLU as the fused C op where it can; the manual path's
        # autograd fallbacks keep the torch ops, so its runs keep their bits
        fusable = cfg.ddpg.backprop == "autograd" and kernels.library() is not None
        self.fused_op: LnRelu | None = fused.ln_relu if fusable else None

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

    def _owner_net(self, owner: Owner) -> Net:
        return self.actor_net if owner == "actor" else self.critic_net

    def _owner_heads(self, owner: str) -> list[FlatParams]:
        return [h for key, h in self.head_nets.items() if key.startswith(owner + "/")]

    def _build_optimisers(self) -> None:
        d, fid, joint = self.cfg.ddpg, self.cfg.fidelity, self.cfg.aux.update == "joint"
        self.actor_sets = self.actor_net.parts + (self._owner_heads("actor") if joint else [])
        self.critic_sets = self.critic_net.parts + (self._owner_heads("critic") if joint else [])
        self.main_opt = StackedAdam(
            [(f.flat, d.actor_lr) for f in self.actor_sets]
            + [(f.flat, d.critic_lr) for f in self.critic_sets],
            d.adam_eps,
            fid.adam_tf_epsilon,
        )
        lr = {"actor": d.actor_lr, "critic": d.actor_lr if fid.legacy_aux_lr_actor else d.critic_lr}
        groups: list[tuple[FlatParams, float]] = []
        if not joint:
            for owner in self.owners:
                sets = [self._owner_net(owner).repr] if self.aux_trains_repr else []
                groups += [(f, lr[owner]) for f in sets + self._owner_heads(owner)]
        self.aux_sets = [f for f, _ in groups]
        self.aux_opt = (
            StackedAdam([(f.flat, lr_) for f, lr_ in groups], d.adam_eps, fid.adam_tf_epsilon)
            if groups
            else None
        )

    # --- the update ---------------------------------------------------------------------------

    def aux_terms(self, owner: Owner, b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses {"<owner>/<loss>": (S,)} on ``owner``'s current representation."""
        return self.aux_terms_of([owner], b)

    def aux_terms_of(self, owners: list[Owner], b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses of several owners in one pass: their representations are stacked on the
        member axis (actor members, then critic members), so each op runs once for all."""
        n = len(owners)
        p = _cat_params([self.owner_params(o) for o in owners], repr_keys(self.critic))
        parts = [b.obs0] + [
            t
            for need, t in (("z1", b.obs1), ("zk", b.obsk), ("zk1", b.obsk1))
            if need in self.needs and t is not None
        ]
        x = torch.cat(parts, 1) if len(parts) > 1 else parts[0]
        z = representation(p, x.repeat(n, 1, 1) if n > 1 else x)
        if not self.aux_trains_repr:
            z = z.detach()
        zs = dict(
            zip(
                ["z0"] + [k for k in ("z1", "zk", "zk1") if k in self.needs],
                z.split(b.obs0.shape[1], 1),
                strict=True,
            )
        )
        rep = (lambda t: t.repeat(n, *([1] * (t.dim() - 1)))) if n > 1 else (lambda t: t)
        act, actk, rew, rewk = (rep(t) for t in (b.act, b.actk, b.rew, b.rewk))
        mask, obs1 = (rep(b.mask) if b.mask is not None else None), rep(b.obs1)
        out: dict[str, Tensor] = {}
        for name, loss in self.losses.items():
            heads = [self.heads.get(f"{o}/{name}") for o in owners]
            head = _cat_params(heads, list(heads[0])) if heads[0] is not None else None  # type: ignore[arg-type]
            zz = (zs["z0"], zs.get("z1"), zs.get("zk"), zs.get("zk1"))
            x_ = AuxBatch(*zz, act, actk, rew, rewk, mask, obs1, head)
            for o, v in zip(owners, loss(x_, self.cfg.aux.lam).chunk(n), strict=True):
                out[f"{o}/{name}"] = v
        return out

    def _combined(self, raw: dict[str, Tensor]) -> dict[Owner, Tensor]:
        """Each owner's aux loss from the raw terms {"<owner>/<loss>": (S,)}."""
        w, ratio = self.cfg.aux.weights, self.cfg.norm.aux_ratio
        return {
            o: combine_aux(
                {k: v for k, v in raw.items() if k.startswith(o + "/")}, self.norm, weights=w, aux_ratio=ratio
            )
            for o in self.owners
        }

    def calibrate(self, b: TrainBatch) -> None:
        """Initial-loss constants, measured once before the first update (spec section 3)."""
        if not self.owners:  # no aux loss: nothing to measure
            return
        with torch.no_grad(), fused_blocks(self.fused_op):
            values = self.aux_terms_of(self.owners, b)
        self.norm.calibrate(values)

    def critic_l2(self) -> Tensor:
        total: Tensor | None = None
        for k, c in self._l2.items():
            w = self.critic[k]
            term = (w * w).sum((1, 2)) * (0.5 * c)
            total = term if total is None else total + term
        assert total is not None
        return total

    def update(self, b: TrainBatch, record: bool = False, diagnose: bool = False) -> dict[str, Tensor]:
        """One train step for every member; returns (S,) statistics when ``record``."""
        if self.manual_main:
            return self._update_manual(b, record, diagnose)
        with fused_blocks(self.fused_op):
            return self._update_autograd(b, record, diagnose)

    def _update_autograd(self, b: TrainBatch, record: bool, diagnose: bool) -> dict[str, Tensor]:
        cfg, stats = self.cfg, {}
        with torch.no_grad():
            q1 = critic(self.critic_t, b.obs1, actor(self.actor_t, b.obs1))
            y = b.rew + (1.0 - b.done) * cfg.ddpg.gamma * q1
        z_c = representation(self.critic, b.obs0)
        q = critic_head(self.critic, z_c, b.act)
        td = q - y
        critic_raw = (td * td).mean(-1) + self.critic_l2()
        # The actor's loss reaches the critic only through the action: the critic's head runs on
        # detached weights and z_c, so one backward pass serves both losses without mixing them.
        frozen = {k: v.detach() for k, v in self.critic_net.head.params.items()}
        actor_raw = -critic_head(frozen, z_c.detach(), actor(self.actor, b.obs0)).mean(-1)
        critic_loss, actor_loss = self.norm.main(critic_raw), self.norm.main(actor_raw)
        joint_raw: dict[str, Tensor] = {}
        if cfg.aux.update == "joint" and self.owners:
            joint_raw = self.aux_terms_of(self.owners, b)
            aux = self._combined(joint_raw)
            if "actor" in aux:
                actor_loss = actor_loss + aux["actor"]
            if "critic" in aux:
                critic_loss = critic_loss + aux["critic"]
        (g_c, flat_c), (g_a, flat_a) = self._grads_of(
            [(critic_loss, self.critic_sets), (actor_loss, self.actor_sets)]
        )
        self.main_opt.step(flat_a + flat_c)  # the optimiser's order: actor sets, then critic
        if record:
            stats.update(
                {
                    "train/loss_critic": critic_raw.detach(),
                    "train/loss_actor": actor_raw.detach(),
                    "train/q_mean": q.detach().mean(-1),
                }
            )
            stats.update(grad_stats("grads/critic", flat_c, self.critic_sets))
            stats.update(grad_stats("grads/actor", flat_a, self.actor_sets))
            stats.update({f"aux/{k}": v.detach() for k, v in joint_raw.items()})
        if self.aux_opt is not None:
            stats.update(self._aux_step(b, record, diagnose, g_a, g_c))
        self._soft_update()
        stats["health"] = health(critic_raw.detach(), actor_raw.detach())
        return stats

    def _soft_update(self) -> None:
        self.actor_t_net.lerp_(self.actor_net, self.cfg.ddpg.tau)
        self.critic_t_net.lerp_(self.critic_net, self.cfg.ddpg.tau)

    def _update_manual(self, b: TrainBatch, record: bool, diagnose: bool) -> dict[str, Tensor]:
        stats, flat_a, flat_c = self.manual.main(b, record)
        if record:
            stats.update(grad_stats("grads/critic", flat_c, self.critic_sets))
            stats.update(grad_stats("grads/actor", flat_a, self.actor_sets))
        if self.aux_opt is not None:
            if self.manual_aux and not diagnose:
                stats.update(self.manual.aux(b, record))
            else:  # the per-term diagnostics need autograd's graph of every term
                g_a = [
                    v
                    for f, g in zip(self.actor_sets, flat_a, strict=True)
                    for v in flat_views(g, f.shapes).values()
                ]
                g_c = [
                    v
                    for f, g in zip(self.critic_sets, flat_c, strict=True)
                    for v in flat_views(g, f.shapes).values()
                ]
                stats.update(self._aux_step(b, record, diagnose, g_a, g_c))
        self._soft_update()
        return stats

    def _aux_step(
        self, b: TrainBatch, record: bool, diagnose: bool, g_a: list[Tensor], g_c: list[Tensor]
    ) -> dict[str, Tensor]:
        assert self.aux_opt is not None
        raw = self.aux_terms_of(self.owners, b)
        total = sum(self._combined(raw).values(), torch.zeros(()))
        stats: dict[str, Tensor] = {}
        if diagnose:
            stats.update(self._diagnose(raw, g_a, g_c))
        _, flat = self._grads(total, self.aux_sets)
        self.aux_opt.step(flat)
        if record:
            stats.update({f"aux/{k}": v.detach() for k, v in raw.items()})
            stats.update(grad_stats("grads/aux", flat, self.aux_sets))
        return stats

    def _diagnose(self, raw: dict[str, Tensor], g_a: list[Tensor], g_c: list[Tensor]) -> dict[str, Tensor]:
        """Per aux term: the L2 norm of its gradient on its owner's g and the cosine with the RL
        gradient there (the thesis' open question of why joint losses fail)."""
        out: dict[str, Tensor] = {}
        rl = {
            "actor": dict(zip(_views(self.actor_sets), g_a, strict=True)),
            "critic": dict(zip(_views(self.critic_sets), g_c, strict=True)),
        }
        for key, value in raw.items():
            owner: Owner = "actor" if key.startswith("actor/") else "critic"
            params = [self.owner_params(owner)[k] for k in repr_keys(self.owner_params(owner))]
            term = combine_aux(
                {key: value}, self.norm, weights=self.cfg.aux.weights, aux_ratio=self.cfg.norm.aux_ratio
            )
            if self.norm.combine == "ratio":
                term = term / len(self.losses)  # its share of the owner's mean over tasks
            g = torch.autograd.grad(term.sum(), params, retain_graph=True, allow_unused=True)
            flat = _flat([torch.zeros_like(p) if gi is None else gi for p, gi in zip(params, g, strict=True)])
            ref = _flat([rl[owner][p] for p in params])
            norm = flat.norm(dim=1)
            out[f"grads/aux/{key}_l2"] = norm
            out[f"grads/aux/{key}_cos"] = (flat * ref).sum(1) / (norm * ref.norm(dim=1)).clamp(min=1e-30)
        return out

    def _grads(self, loss: Tensor, sets: list[FlatParams]) -> tuple[list[Tensor], list[Tensor]]:
        """Gradients of loss.sum() on ``sets`` as applied (after the normaliser): per tensor and
        laid out as the sets' flat buffers."""
        views = _views(sets)
        return self._finish(sets, views, torch.autograd.grad(loss.sum(), views, allow_unused=True))

    def _grads_of(
        self, parts: list[tuple[Tensor, list[FlatParams]]]
    ) -> list[tuple[list[Tensor], list[Tensor]]]:
        """:meth:`_grads` of several losses, each reaching only its own sets, from one backward
        pass of their sum."""
        views = [_views(sets) for _, sets in parts]
        total = sum((loss.sum() for loss, _ in parts), torch.zeros(()))
        raw = torch.autograd.grad(total, [v for vs in views for v in vs], allow_unused=True)
        out, i = [], 0
        for (_, sets), vs in zip(parts, views, strict=True):
            out.append(self._finish(sets, vs, raw[i : i + len(vs)]))
            i += len(vs)
        return out

    def _finish(
        self, sets: list[FlatParams], views: list[Tensor], raw: Any
    ) -> tuple[list[Tensor], list[Tensor]]:
        grads = self.norm.grads(
            [torch.zeros_like(v) if g is None else g for v, g in zip(views, raw, strict=True)]
        )
        flats, i = [], 0
        for f in sets:
            n = len(f.params)
            flats.append(f.flatten(grads[i : i + n]))
            i += n
        return grads, flats

    # --- persistence --------------------------------------------------------------------------

    def member_state(self, s: int) -> dict[str, Any]:
        """Everything of member s, sliced out of the stacked tensors."""

        def sl(p: Params) -> dict[str, Tensor]:
            return {k: v.detach()[s].clone() for k, v in p.items()}

        return {
            "actor": sl(self.actor),
            "critic": sl(self.critic),
            "actor_t": sl(self.actor_t),
            "critic_t": sl(self.critic_t),
            "heads": {k: sl(h) for k, h in self.heads.items()},
            "main_opt": self.main_opt.member_state(s),
            "aux_opt": self.aux_opt.member_state(s) if self.aux_opt else None,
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
        self.main_opt.load_member_states([st["main_opt"] for st in states])
        if self.aux_opt is not None:
            self.aux_opt.load_member_states([st["aux_opt"] for st in states])
        self.norm.load_state_dict(_stack_tree([st["norm"] for st in states]))


def _cat_params(ps: list[Params], keys: list[str]) -> Params:
    return {k: ps[0][k] for k in keys} if len(ps) == 1 else {k: torch.cat([p[k] for p in ps]) for k in keys}


def _views(sets: list[FlatParams]) -> list[Tensor]:
    return [v for f in sets for v in f.params.values()]


def _flat(ts: list[Tensor]) -> Tensor:
    return torch.cat([t.reshape(t.shape[0], -1) for t in ts], 1)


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
