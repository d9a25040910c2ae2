"""The update's gradients by hand-written backward passes (``ddpg.backprop = manual``).

The same computation as :class:`~roboaux_lab.agent.gradients.autograd.AutogradPath`, in fewer
operations:

* one stacked pass runs the four representations [actor', actor, critic, critic'] (the target
  pair on s', the online pair on s): :class:`~roboaux_lab.agent.parts.PackNets` keeps them side
  by side in banks, so the stacked weights are views, not copies;
* one pass of the critic heads [critic, critic'] scores (s, a) and (s, mu(s)) for the critic
  and (s', mu'(s')) for the target at once (the target's rows are doubled to share the shape);
* gradients flow backwards by hand; the actor's loss reaches the critic head only as the action
  gradient (nothing lands on the critic's parameters);
* the critic's L2 term lives on the flat buffers (one coefficient per float);
* the aux step takes each loss's closed-form dL/dz and backpropagates once through the stacked
  owners' representations (:mod:`~roboaux_lab.agent.gradients.shared`, where the aux groups of a
  mixed pack that read the same blocks of the same owners share one such pass).

It implements exactly the networks of :mod:`roboaux_lab.agent.networks` (Dense -> [LayerNorm] ->
ReLU blocks, tanh actor head, the action entering the critic after its representation):
:meth:`ManualPath.supports` checks their layout and forward against it, and the agent refuses
``ddpg.backprop = manual`` where they differ. Steps without a closed form go to autograd
(:meth:`ManualPath.autograd_steps`). Every op is member-wise, so packs equal solo runs exactly.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor

from roboaux_lab.agent import kernels
from roboaux_lab.agent.diagnostics import health
from roboaux_lab.agent.gradients import MainResult, Step
from roboaux_lab.agent.gradients import backprop as bp
from roboaux_lab.agent.gradients.checks import manual_refusal
from roboaux_lab.agent.gradients.heads import Heads, head_refusal
from roboaux_lab.agent.gradients.shared import AuxStep
from roboaux_lab.agent.parts import Objective, Optimisers, PackNets, TrainBatch
from roboaux_lab.config import RunConfig
from roboaux_lab.losses.combine import term_weights
from roboaux_lab.losses.normalisers.base import Stateless
from roboaux_lab.stacked import FlatParams, Params, const, flat_views


class ManualPath:
    name: ClassVar[str] = "manual"

    def __init__(self, cfg: RunConfig, nets: PackNets, objective: Objective, optim: Optimisers) -> None:
        kernels.library()  # built (or found missing, or refused) now, not in the first update
        # main() feeds the 4S pass [s', s, s, s'] and reads its rows in this order
        assert PackNets.REPR_ROWS == ("actor_t", "actor", "critic", "critic_t"), PackNets.REPR_ROWS
        self.cfg, self.nets, self.objective, self.optim = cfg, nets, objective, optim
        assert nets.stacked_reprs, "the manual path needs the (4, S, P) representation bank (supports())"
        s = self.members = nets.members
        self.rshape = rshape = nets.actor.repr.shapes
        if optim.main is not None:  # an aux group of a mixed pack has no main step (row views)
            # the banks' rows as stacked parameters: [actor', actor, critic, critic']
            # representations, [actor', actor] and [critic, critic'] heads
            self.reprs = flat_views(nets.repr_bank.view(4 * s, -1), rshape)
            self.actor_heads = flat_views(nets.actor_bank.view(2 * s, -1), nets.actor.head.shapes)
            self.critic_heads = flat_views(nets.critic_bank.view(2 * s, -1), nets.critic.head.shapes)
            # the online members' views, sliced once (the banks never move)
            self.online_reprs = _rows(self.reprs, s, 3 * s)  # [actor, critic]
            self.online_critic_head = _rows(self.critic_heads, s)
            self.online_actor_head = _rows(self.actor_heads, s, 2 * s)
            # c/2 ||W||^2 over the critic's kernels as one coefficient per float of its buffers
            self.l2 = [(f, _coefficients(f, objective.l2)) for f in nets.critic.parts]
            # flat gradient buffers the backward writes into (the padding stays zero): the
            # online [actor, critic] representations, the actor's and the critic's heads
            self.g_repr = torch.zeros(2 * s, nets.actor.repr.width)
            self.g_actor_head = torch.zeros(s, nets.actor.head.width)
            self.g_critic_head = torch.zeros(s, nets.critic.head.width)
            self.g_repr_views = flat_views(self.g_repr, rshape)
            self.g_actor_head_views = flat_views(self.g_actor_head, nets.actor.head.shapes)
            self.g_critic_head_views = flat_views(self.g_critic_head, nets.critic.head.shapes)
        # the aux owners' representations, stacked (actor members, then critic members): views
        # where the rows are adjacent; in a row view of a pack the two owners' rows are not, and
        # a reshape would copy once and go stale, so aux() gathers them at every step
        rows = [PackNets.REPR_ROWS.index(o) for o in objective.owners] or [1]
        self.owner_bank = nets.repr_bank[min(rows) : max(rows) + 1]
        adjacent = self.owner_bank.is_contiguous()
        self.owner_repr = self._owner_views() if adjacent else None
        k = max(len(objective.owners), 1)
        self.g_owner = torch.zeros(k * s, nets.actor.repr.width)  # the aux step's, owners stacked
        self.g_owner_views = flat_views(self.g_owner, rshape)
        self.identity_grads = type(objective.norm).grads is Stateless.grads  # no gradient transform
        self.loss_names = list(objective.losses)
        w, ratio = objective.weights, objective.aux_ratio
        names, norm = self.loss_names, objective.norm
        self.term_weights = term_weights(names, norm, weights=w, aux_ratio=ratio) if names else None
        # losses with heads of their own (predict): closed forms through the heads (heads.py)
        self.head_why = head_refusal(objective, nets) if optim.aux is not None and nets.heads else None
        ok = optim.aux is not None and nets.heads and self.head_why is None
        self.heads = Heads(nets, objective, optim) if ok else None
        self._alone: AuxStep | None = None  # this path's aux step on its own (built on first use)

    def _owner_views(self) -> Params:
        bank = self.owner_bank
        return flat_views(bank.reshape(-1, bank.shape[-1]), self.rshape)  # a copy if not contiguous

    @classmethod
    def supports(cls, cfg: RunConfig) -> str | None:
        return manual_refusal(cfg)

    def autograd_steps(self) -> dict[Step, str]:
        out: dict[Step, str] = {}
        obj = self.objective
        if self.cfg.aux.update == "joint" and obj.owners:
            out["main"] = "aux.update = joint puts the aux terms in the main losses"
        if self.optim.aux is not None:
            open_form = [
                n for n, lo in obj.losses.items() if not hasattr(lo, "grad") and not hasattr(lo, "head_grad")
            ]
            if open_form:
                verb = "has" if len(open_form) == 1 else "have"
                out["aux"] = f"{', '.join(open_form)} {verb} no closed form"
            elif self.head_why is not None:  # e.g. a head beside a representation loss
                out["aux"] = self.head_why
            elif not obj.trains_repr and self.heads is None:
                out["aux"] = "the aux losses train only their heads"
        return out

    @property
    def ops(self) -> str:
        return "fused C kernels" if kernels.library() is not None else "torch ops"

    # --- the actor and critic step ------------------------------------------------------------

    def main(self, b: TrainBatch, record: bool) -> MainResult:
        cfg, s, norm = self.cfg, self.members, self.objective.norm
        main_adam = self.optim.main
        assert main_adam is not None, "an aux group's path has no main step"
        n, width = b.obs0.shape[1], cfg.net.width
        with torch.no_grad():
            z4, tape = bp.representation_fwd(self.reprs, (b.obs1, b.obs0, b.obs0, b.obs1))  # parts: no cat
            z_pi = z4[: 2 * s]
            mu2 = bp.actor_head_fwd(self.actor_heads, z_pi)  # [mu'(s'), mu(s)]
            mu = mu2[s:]
            # critic-head rows: critic [(z_c, a), (z_c, mu)], critic' [(z_c', mu'), (z_c', mu')]
            inp = torch.empty(2, s, 2, n, width + b.act.shape[-1])
            inp[..., :width] = z4[2 * s :].view(2, s, 1, n, width)
            inp[0, :, 0, :, width:] = b.act
            inp[0, :, 1, :, width:] = mu
            inp[1, :, :, :, width:] = mu2[:s].unsqueeze(1)
            qq, h, c_h = bp.critic_head_fwd(self.critic_heads, inp.view(2 * s, 2 * n, -1))  # (2S, 2B)
            disc = torch.rsub(b.done, const(1.0, b.done)) * const(cfg.ddpg.gamma, b.done)
            td = qq[:s, :n] - torch.addcmul(b.rew, disc, qq[s:, :n])  # Q - (r + gamma (1 - d) Q')
            critic_raw = (td * td).sum(-1) * const(1.0 / n, td)
            l2 = self._l2_value()
            if l2 is not None:  # ddpg.critic_l2 = 0: no term (adding its zeros gave the same bits)
                critic_raw = critic_raw + l2
            actor_raw = qq[:s, n:].sum(-1) * const(-1.0 / n, qq)
            d_c, d_a = norm.main_slope(critic_raw), norm.main_slope(actor_raw)

            # dL/dQ of every online row: the critic's on (s, a), the actor's on (s, mu(s))
            g_q = torch.empty(s, 2 * n, 1)
            g_q[:, :n, 0] = td * _times(d_c, 2.0 / n, td)
            g_q[:, n:, 0] = _times(d_a, -1.0 / n, td)
            gc: dict[str, Tensor] = dict(self.g_critic_head_views)  # destinations (see backprop)
            w_out = self.online_critic_head["q.out.w"]
            bp.linear_bwd(h[:s, :n], w_out, g_q[:, :n], gc, "q.out", need_input=False)  # dW, db: critic rows
            g_h = g_q * w_out.transpose(1, 2)  # dL/dh of every row (the actor's reach only its action)
            g_x = bp.block_bwd(self.online_critic_head, "q.h", _cache_rows(c_h, 0, s), g_h, gc, rows=n)
            assert g_x is not None
            g_pre = g_x[:, n:, width:] * torch.addcmul(const(1.0, mu), mu, mu, value=-1.0)  # tanh' = 1 - mu^2
            ga: dict[str, Tensor] = dict(self.g_actor_head_views)
            g_za = bp.linear_bwd(z_pi[s:], self.online_actor_head["pi.w"], g_pre, ga, "pi")
            assert g_za is not None
            g_r: dict[str, Tensor] = dict(self.g_repr_views)
            online = [_cache_rows(c, s, 3 * s) for c in tape]  # the pair [actor, critic] of the 4S pass
            bp.representation_bwd(self.online_reprs, online, torch.cat([g_za, g_x[:, :n, :width]]), g_r)
            g_rflat = self.g_repr
            flat_a = [g_rflat[:s], self.g_actor_head]
            flat_c = [g_rflat[s:], self.g_critic_head]
            lib = kernels.library()
            for i, (f, coef) in enumerate(self.l2):
                if coef is not None:
                    scale = _times(d_c, 2.0, coef)
                    if lib is None:
                        flat_c[i] = torch.addcmul(flat_c[i], f.flat, coef * scale)
                    else:  # the same bits in one pass, without the (S, P) coef * scale
                        per = scale.expand(s).contiguous() if scale.dim() == 0 else scale.view(s)
                        flat_c[i] = kernels.l2_grad(lib, flat_c[i], f.flat, coef, per)
            flat_a = self._normalised(self.optim.actor_sets, flat_a)
            flat_c = self._normalised(self.optim.critic_sets, flat_c)
            main_adam.step(flat_a + flat_c)
        stats: dict[str, Tensor] = {"health": health(critic_raw, actor_raw)}
        if record:
            stats["train/loss_critic"] = critic_raw
            stats["train/loss_actor"] = actor_raw
            stats["train/q_mean"] = qq[:s, :n].sum(-1) * const(1.0 / n, qq)
        return MainResult(stats, flat_a, flat_c)

    def _l2_value(self) -> Tensor | None:
        total: Tensor | None = None
        for f, coef in self.l2:
            if coef is not None:
                term = (f.flat * f.flat * coef).sum(1)
                total = term if total is None else total + term
        return total

    def _normalised(self, sets: list[FlatParams], flats: list[Tensor]) -> list[Tensor]:
        """The normaliser's gradient transform (clipping) on per-tensor views of flat gradients."""
        if self.identity_grads:
            return flats
        views = [v for f, g in zip(sets, flats, strict=True) for v in flat_views(g, f.shapes).values()]
        grads = self.objective.norm.grads(views)
        out, i = [], 0
        for f in sets:
            out.append(f.flatten(grads[i : i + len(f.shapes)]))
            i += len(f.shapes)
        return out

    # --- the aux step -------------------------------------------------------------------------

    def aux(self, b: TrainBatch, record: bool) -> dict[str, Tensor]:
        """The separate aux step: the closed-form dL/dz of every loss, one backward through g
        (:mod:`~roboaux_lab.agent.gradients.shared`, which also runs several groups' at once)."""
        if self._alone is None:
            self._alone = AuxStep([self])
        return self._alone.run([b], record)[0]


def _times(x: Tensor | float, c: float, like: Tensor) -> Tensor:
    """x * c as a column (S, 1) for a per-member x, else a 0-d constant (no Python scalars)."""
    return x.unsqueeze(-1) * const(c, like) if isinstance(x, Tensor) else const(x * c, like)


def _rows(p: Params, a: int, b: int | None = None) -> Params:
    """Members [a, b) of stacked parameters (members [0, a) when b is None)."""
    return {k: (v[:a] if b is None else v[a:b]) for k, v in p.items()}


def _cache_rows(c: bp.BlockCache, a: int, b: int) -> bp.BlockCache:
    return type(c)(bp.member_rows(c.x, a, b), *(None if t is None else t[a:b] for t in c[1:]))  # type: ignore[arg-type]


def _coefficients(f: FlatParams, l2: dict[str, float]) -> Tensor | None:
    """0.5 c per float of the kernels in ``f`` that carry L2 (0 elsewhere); None if there are none."""
    coef = torch.zeros(f.width)
    off, hit = 0, False
    for key, size in f.sizes.items():
        if key in l2:
            coef[off : off + size] = 0.5 * l2[key]
            hit = True
        off += size
    return coef if hit else None
