"""The train step with hand-written backward passes (``ddpg.backprop = manual``).

The same computation as :meth:`PackAgent.update` with autograd, in fewer operations:

* one stacked pass runs the four representations [actor', actor, critic, critic'] (the target
  pair on s', the online pair on s): the parameter banks of :class:`PackAgent` hold them side
  by side, so the stacked weights are views, not copies;
* one pass of the critic heads [critic, critic'] scores (s, a) and (s, mu(s)) for the critic
  and (s', mu'(s')) for the target at once (the target's rows are doubled to share the shape);
* gradients flow backwards by hand; the actor's loss reaches the critic head only as the action
  gradient (nothing lands on the critic's parameters);
* the critic's L2 term lives on the flat buffers (one coefficient per float);
* the aux step takes each loss's analytic dL/dz and backpropagates once through the stacked
  owners' representations.

A member's bits do not depend on its pack (every op is member-wise), so packs still equal solo
runs exactly. Against autograd the gradients agree to float rounding (tests/agent/test_backprop).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from roboaux_lab.agent import backprop as bp
from roboaux_lab.agent import kernels
from roboaux_lab.agent.networks import repr_keys
from roboaux_lab.losses.combine import stacked_slopes, term_weights
from roboaux_lab.losses.functional import Coefs, PairTerms, add_coefs, z_grads
from roboaux_lab.losses.normalisers.base import Stateless
from roboaux_lab.stacked import FlatParams, Params, const, flat_views, linear

if TYPE_CHECKING:
    from roboaux_lab.agent.ddpg import PackAgent, TrainBatch


class ManualStep:
    def __init__(self, ag: PackAgent) -> None:
        if ag.cfg.ddpg.backprop == "manual":
            kernels.library()  # built (or found missing, or refused) now, not in the first update
        self.ag = ag
        s = ag.actor_net.repr.members
        self.s = s
        rshape = ag.actor_net.repr.shapes
        self.r4 = flat_views(ag.repr_bank.view(4 * s, -1), rshape)  # [actor', actor, critic, critic']
        self.pi2 = flat_views(ag.actor_bank.view(2 * s, -1), ag.actor_net.head.shapes)  # [actor', actor]
        self.q2 = flat_views(ag.critic_bank.view(2 * s, -1), ag.critic_net.head.shapes)  # [critic, critic']
        # the aux owners' representations, stacked (actor members, then critic members)
        bank_row = {"actor": 1, "critic": 2}
        first, last = (bank_row[ag.owners[0]], bank_row[ag.owners[-1]]) if ag.owners else (1, 1)
        self.owner_repr = flat_views(
            ag.repr_bank[first : last + 1].reshape(-1, ag.repr_bank.shape[-1]), rshape
        )
        # the online members' views, sliced once (the banks never move)
        self.r_online = _rows(self.r4, s, 3 * s)  # [actor, critic]
        self.q_online = _rows(self.q2, s)
        self.pi_online = _rows(self.pi2, s, 2 * s)
        # c/2 ||W||^2 over the critic's kernels as one coefficient per float of its buffers
        self.l2 = [(f, _coefficients(f, ag._l2)) for f in ag.critic_net.parts]
        self.identity_grads = type(ag.norm).grads is Stateless.grads  # no gradient transform
        self.loss_names = list(ag.losses)
        w, ratio = ag.cfg.aux.weights, ag.cfg.norm.aux_ratio
        self.term_weights = (
            term_weights(self.loss_names, ag.norm, weights=w, aux_ratio=ratio) if ag.losses else None
        )

    # --- the actor and critic step ------------------------------------------------------------

    def main(self, b: TrainBatch, record: bool) -> tuple[dict[str, Tensor], list[Tensor], list[Tensor]]:
        """Steps the actor and critic; returns statistics and their applied flat gradients."""
        ag, cfg, s = self.ag, self.ag.cfg, self.s
        n, width = b.obs0.shape[1], cfg.net.width
        with torch.no_grad():
            z4, tape = bp.representation_fwd(self.r4, torch.cat([b.obs1, b.obs0, b.obs0, b.obs1]))
            z_pi = z4[: 2 * s]
            mu2 = torch.tanh(linear(z_pi, self.pi2["pi.w"], self.pi2["pi.b"]))  # [mu'(s'), mu(s)]
            mu = mu2[s:]
            # critic-head rows: critic [(z_c, a), (z_c, mu)], critic' [(z_c', mu'), (z_c', mu')]
            inp = torch.empty(2, s, 2, n, width + b.act.shape[-1])
            inp[..., :width] = z4[2 * s :].view(2, s, 1, n, width)
            inp[0, :, 0, :, width:] = b.act
            inp[0, :, 1, :, width:] = mu
            inp[1, :, :, :, width:] = mu2[:s].unsqueeze(1)
            x_q = inp.view(2 * s, 2 * n, -1)
            h, c_h = bp.block_fwd(self.q2, "q.h", x_q)
            qq = linear(h, self.q2["q.out.w"], self.q2["q.out.b"]).squeeze(-1)  # (2S, 2B)
            disc = torch.rsub(b.done, const(1.0, b.done)) * const(cfg.ddpg.gamma, b.done)
            td = qq[:s, :n] - torch.addcmul(b.rew, disc, qq[s:, :n])  # Q - (r + gamma (1 - d) Q')
            critic_raw = (td * td).sum(-1) * const(1.0 / n, td) + self._l2_value()
            actor_raw = qq[:s, n:].sum(-1) * const(-1.0 / n, qq)
            d_c, d_a = ag.norm.main_slope(critic_raw), ag.norm.main_slope(actor_raw)

            # dL/dQ of every online row: the critic's on (s, a), the actor's on (s, mu(s))
            g_q = torch.empty(s, 2 * n, 1)
            g_q[:, :n, 0] = td * _times(d_c, 2.0 / n, td)
            g_q[:, n:, 0] = _times(d_a, -1.0 / n, td)
            gc: dict[str, Tensor] = {}
            w_out = self.q_online["q.out.w"]
            bp.linear_bwd(h[:s, :n], w_out, g_q[:, :n], gc, "q.out", need_input=False)  # dW, db: critic rows
            g_h = g_q * w_out.transpose(1, 2)  # dL/dh of every row (the actor's reach only its action)
            g_x = bp.block_bwd(self.q_online, "q.h", _cache_rows(c_h, 0, s), g_h, gc, rows=n)
            assert g_x is not None
            g_pre = g_x[:, n:, width:] * torch.addcmul(const(1.0, mu), mu, mu, value=-1.0)  # tanh' = 1 - mu^2
            ga: dict[str, Tensor] = {}
            g_za = bp.linear_bwd(z_pi[s:], self.pi_online["pi.w"], g_pre, ga, "pi")
            assert g_za is not None
            g_r: dict[str, Tensor] = {}
            online = [_cache_rows(c, s, 3 * s) for c in tape]  # the pair [actor, critic] of the 4S pass
            bp.representation_bwd(self.r_online, online, torch.cat([g_za, g_x[:, :n, :width]]), g_r)
            g_rflat = ag.actor_net.repr.flatten([g_r[k] for k in ag.actor_net.repr.shapes])
            flat_a = [g_rflat[:s], ag.actor_net.head.flatten([ga[k] for k in ag.actor_net.head.shapes])]
            flat_c = [g_rflat[s:], ag.critic_net.head.flatten([gc[k] for k in ag.critic_net.head.shapes])]
            for i, (f, coef) in enumerate(self.l2):
                if coef is not None:
                    flat_c[i] = torch.addcmul(flat_c[i], f.flat, coef * _times(d_c, 2.0, coef))
            flat_a = self._normalised(ag.actor_sets, flat_a)
            flat_c = self._normalised(ag.critic_sets, flat_c)
            ag.main_opt.step(flat_a + flat_c)
        stats: dict[str, Tensor] = {"health": health(critic_raw, actor_raw)}
        if record:
            stats["train/loss_critic"] = critic_raw
            stats["train/loss_actor"] = actor_raw
            stats["train/q_mean"] = qq[:s, :n].sum(-1) * const(1.0 / n, qq)
        return stats, flat_a, flat_c

    def _l2_value(self) -> Tensor:
        total: Tensor | None = None
        for f, coef in self.l2:
            if coef is not None:
                term = (f.flat * f.flat * coef).sum(1)
                total = term if total is None else total + term
        assert total is not None
        return total

    def _normalised(self, sets: list[FlatParams], flats: list[Tensor]) -> list[Tensor]:
        """The normaliser's gradient transform (clipping) on per-tensor views of flat gradients."""
        if self.identity_grads:
            return flats
        views = [v for f, g in zip(sets, flats, strict=True) for v in flat_views(g, f.shapes).values()]
        grads = self.ag.norm.grads(views)
        out, i = [], 0
        for f in sets:
            out.append(f.flatten(grads[i : i + len(f.shapes)]))
            i += len(f.shapes)
        return out

    # --- the aux step -------------------------------------------------------------------------

    def aux(self, b: TrainBatch, record: bool) -> dict[str, Tensor]:
        """The separate aux step: analytic dL/dz of every loss, one backward through g."""
        ag, s = self.ag, self.s
        assert ag.aux_opt is not None
        owners, k = ag.owners, len(ag.owners)
        names = ["z0"] + [z for z in ("z1", "zk", "zk1") if z in ag.needs]
        with torch.no_grad():
            x = _inputs(b, names)
            z, tape = bp.representation_fwd(self.owner_repr, torch.cat([x] * k) if k > 1 else x)
            # owners on a leading axis (k, S, ...): the batch data broadcast over it, unrepeated
            zs = dict(zip(names, z.view(k, s, *z.shape[1:]).split(b.obs0.shape[1], 2), strict=True))
            t = PairTerms(
                zs["z0"],
                zs.get("z1"),
                zs.get("zk"),
                zs.get("zk1"),
                b.act,
                b.actk,
                b.rew,
                b.rewk,
                ag.cfg.aux.lam,
                b.mask,
            )
            names_l = self.loss_names
            values, coefs = [], []
            for loss in ag.losses.values():
                value, c = loss.grad(t)  # type: ignore[attr-defined]
                values.append(value)
                coefs.append(c)
            stacked = torch.stack(values)  # (loss, owner, member)
            assert self.term_weights is not None
            slopes = stacked_slopes(stacked, names_l, list(owners), ag.norm, self.term_weights).unsqueeze(-1)
            total: Coefs = {}
            for li, c in enumerate(coefs):
                add_coefs(total, c, slopes[li])
            g_z = torch.empty_like(z)  # every piece's gradient written in place: no concatenation
            n_b = b.obs0.shape[1]
            g4 = g_z.view(k, s, len(names) * n_b, -1)
            z_grads(t, total, {zn: g4[:, :, i * n_b : (i + 1) * n_b] for i, zn in enumerate(names)})
            g_r: dict[str, Tensor] = {}
            bp.representation_bwd(self.owner_repr, tape, g_z, g_r)
            keys = repr_keys(ag.critic)
            flat = ag.actor_net.repr.flatten([g_r[key] for key in keys])
            flats = self._normalised(ag.aux_sets, list(flat.split(s)))
            ag.aux_opt.step(flats)
        stats: dict[str, Tensor] = {}
        if record:
            for li, n in enumerate(names_l):
                stats.update({f"aux/{o}/{n}": stacked[li, i] for i, o in enumerate(owners)})
            stats.update(grad_stats("grads/aux", flats, ag.aux_sets))
        return stats


def health(critic: Tensor, actor: Tensor) -> Tensor:
    """0 per member while both losses are finite, NaN once either is not. Summed over a cycle
    it flags divergence; x * 0 cannot overflow, where a sum of huge finite losses could."""
    zero = const(0.0, critic)
    return torch.addcmul(critic * zero, actor, zero)


def _times(x: Tensor | float, c: float, like: Tensor) -> Tensor:
    """x * c as a column (S, 1) for a per-member x, else a 0-d constant (no Python scalars)."""
    return x.unsqueeze(-1) * const(c, like) if isinstance(x, Tensor) else const(x * c, like)


def _rows(p: Params, a: int, b: int | None = None) -> Params:
    """Members [a, b) of stacked parameters (members [0, a) when b is None)."""
    return {k: (v[:a] if b is None else v[a:b]) for k, v in p.items()}


def _cache_rows(c: bp.BlockCache, a: int, b: int) -> bp.BlockCache:
    return type(c)(*(None if t is None else t[a:b] for t in c))  # type: ignore[arg-type]


def _inputs(b: TrainBatch, names: list[str]) -> Tensor:
    """The normalised observations of ``names`` side by side on the batch axis."""
    if b.obs_all is not None and b.obs_all.shape[1] == len(names) * b.obs0.shape[1]:
        return b.obs_all  # the batch was drawn as exactly these, in this order
    obs = {"z0": b.obs0, "z1": b.obs1, "zk": b.obsk, "zk1": b.obsk1}
    parts = [t for t in (obs[z] for z in names) if t is not None]
    return torch.cat(parts, 1) if len(parts) > 1 else parts[0]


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


def grad_stats(prefix: str, flats: list[Tensor], sets: list[FlatParams]) -> dict[str, Tensor]:
    """mean |g| over the flat gradient (the code's grads/*, figure 8) and its L2 norm, per member."""
    flat = torch.cat(flats, 1) if len(flats) > 1 else flats[0]
    count = sum(sum(f.sizes.values()) for f in sets)  # the padding holds zeros
    return {prefix: flat.abs().sum(1) / count, f"{prefix}_l2": flat.norm(dim=1)}
