"""The update's gradients through PyTorch autograd (``ddpg.backprop = autograd``, and the steps
the manual path leaves to it).

main: y = r + (1 - done) gamma Q'(s', mu'(s')) on the targets; critic loss mean (Q(s, a) - y)^2
(+ L2 unless ``ddpg.critic_l2 = 0``) and actor loss -mean Q(s, mu(s)), each through the
normaliser (with aux.update = joint, plus each owner's combined aux loss); one backward pass,
one Adam step. The action enters the critic where ``net.critic_action`` says.
aux: every aux term of every owner on the *updated* representations, weighted, normalised and
combined; one step of the separate Adam (and, on a diagnostics step, each term's gradient).

With ``fused`` (the C op of :mod:`roboaux_lab.agent.fused`) the LayerNorm blocks run as one
autograd node each; None keeps the torch ops (and the bits of runs made before the op existed).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor

from roboaux_lab.agent import diagnostics
from roboaux_lab.agent.gradients import MainResult, Step
from roboaux_lab.agent.networks import actor, critic, critic_head, critic_input, repr_keys, representation
from roboaux_lab.agent.parts import Objective, Optimisers, PackNets, TrainBatch
from roboaux_lab.config import Owner, RunConfig
from roboaux_lab.losses import AuxBatch
from roboaux_lab.stacked import FlatParams, LnRelu, Params, fused_blocks


class AutogradPath:
    name: ClassVar[str] = "autograd"

    def __init__(
        self, cfg: RunConfig, nets: PackNets, objective: Objective, optim: Optimisers, fused: LnRelu | None
    ) -> None:
        self.cfg, self.nets, self.objective, self.optim = cfg, nets, objective, optim
        self.fused = fused
        self.heads = {k: h.params for k, h in nets.heads.items()}

    @classmethod
    def supports(cls, cfg: RunConfig) -> str | None:
        return None  # every network, loss and normaliser: autograd differentiates what runs

    def autograd_steps(self) -> dict[Step, str]:
        return {}

    @property
    def ops(self) -> str:
        return "fused C kernels" if self.fused is not None else "torch ops"

    # --- the steps ----------------------------------------------------------------------------

    def main(self, b: TrainBatch, record: bool) -> MainResult:
        with fused_blocks(self.fused):
            return self._main(b, record)

    def _main(self, b: TrainBatch, record: bool) -> MainResult:
        cfg, nets, obj, optim = self.cfg, self.nets, self.objective, self.optim
        c_p, a_p = nets.critic.params, nets.actor.params
        with torch.no_grad():
            q1 = critic(nets.critic_t.params, b.obs1, actor(nets.actor_t.params, b.obs1))
            y = b.rew + (1.0 - b.done) * cfg.ddpg.gamma * q1
        z_c = representation(c_p, critic_input(c_p, b.obs0, b.act))
        q = critic_head(c_p, z_c, b.act)
        td = q - y
        critic_raw = (td * td).mean(-1)
        l2 = obj.critic_l2(c_p)
        if l2 is not None:  # ddpg.critic_l2 = 0: no term (adding its zeros gave the same bits)
            critic_raw = critic_raw + l2
        # The actor's loss reaches the critic only through the action: the critic runs on detached
        # weights (after_repr: its head on z_c, detached), so one backward pass serves both losses
        # without mixing them.
        if nets.stacked_reprs:
            frozen = {k: v.detach() for k, v in nets.critic.head.params.items()}
            actor_raw = -critic_head(frozen, z_c.detach(), actor(a_p, b.obs0)).mean(-1)
        else:  # the action at the critic's input: the whole critic runs again on [s, mu(s)]
            frozen = {k: v.detach() for k, v in c_p.items()}
            actor_raw = -critic(frozen, b.obs0, actor(a_p, b.obs0)).mean(-1)
        critic_loss, actor_loss = obj.norm.main(critic_raw), obj.norm.main(actor_raw)
        joint_raw: dict[str, Tensor] = {}
        if cfg.aux.update == "joint" and obj.owners:
            joint_raw = self.aux_terms(obj.owners, b)
            aux = obj.combined(joint_raw)
            if "actor" in aux:
                actor_loss = actor_loss + aux["actor"]
            if "critic" in aux:
                critic_loss = critic_loss + aux["critic"]
        flat_c, flat_a = self._grads_of([(critic_loss, optim.critic_sets), (actor_loss, optim.actor_sets)])
        assert optim.main is not None, "an aux group's path has no main step"
        optim.main.step(flat_a + flat_c)  # the optimiser's order: actor sets, then critic
        stats: dict[str, Tensor] = {"health": diagnostics.health(critic_raw.detach(), actor_raw.detach())}
        if record:
            stats["train/loss_critic"] = critic_raw.detach()
            stats["train/loss_actor"] = actor_raw.detach()
            stats["train/q_mean"] = q.detach().mean(-1)
            stats.update({f"aux/{k}": v.detach() for k, v in joint_raw.items()})
        return MainResult(stats, flat_a, flat_c)

    def aux(self, b: TrainBatch, record: bool, rl: MainResult | None = None) -> dict[str, Tensor]:
        """The separate aux step; with ``rl`` (the main step's result) also each term's gradient
        norm and its cosine with the RL gradient (the per-epoch diagnostics)."""
        with fused_blocks(self.fused):
            return self._aux(b, record, rl)

    def _aux(self, b: TrainBatch, record: bool, rl: MainResult | None) -> dict[str, Tensor]:
        obj, optim = self.objective, self.optim
        assert optim.aux is not None
        raw = self.aux_terms(obj.owners, b)
        total = sum(obj.combined(raw).values(), torch.zeros(()))
        stats: dict[str, Tensor] = {}
        if rl is not None:
            owners: dict[Owner, tuple[list[FlatParams], list[Tensor]]] = {
                "actor": (optim.actor_sets, rl.flat_actor),
                "critic": (optim.critic_sets, rl.flat_critic),
            }
            stats.update(diagnostics.per_term(raw, obj, self.nets, owners))
        (flat,) = self._grads_of([(total, optim.aux_sets)])
        optim.aux.step(flat)
        if record:
            stats.update({f"aux/{k}": v.detach() for k, v in raw.items()})
            stats.update(diagnostics.grad_stats("grads/aux", flat, optim.aux_sets))
        return stats

    # --- the aux losses' forward --------------------------------------------------------------

    def aux_terms(self, owners: list[Owner], b: TrainBatch) -> dict[str, Tensor]:
        """Raw aux losses {"<owner>/<loss>": (S,)} of several owners in one pass: their
        representations are stacked on the member axis (actor members, then critic members), so
        each op runs once for all."""
        with fused_blocks(self.fused):
            return self._aux_terms(owners, b)

    def _aux_terms(self, owners: list[Owner], b: TrainBatch) -> dict[str, Tensor]:
        nets, obj, n = self.nets, self.objective, len(owners)
        parts = [b.obs0] + [
            t
            for need, t in (("z1", b.obs1), ("zk", b.obsk), ("zk1", b.obsk1))
            if need in obj.needs and t is not None
        ]
        x = torch.cat(parts, 1) if len(parts) > 1 else parts[0]
        names = ["z0"] + [k for k in ("z1", "zk", "zk1") if k in obj.needs]
        if nets.stacked_reprs:
            p = _cat_params([nets.owner(o).params for o in owners], repr_keys(nets.critic.params))
            z = representation(p, x.repeat(n, 1, 1) if n > 1 else x)
        else:  # the critic's g reads [s, a]: one pass per owner (docs/fidelity.md)
            z = torch.cat(
                [representation(nets.owner(o).params, self._owner_input(o, x, names, b)) for o in owners]
            )
        if not obj.trains_repr:
            z = z.detach()
        zs = dict(zip(names, z.split(b.obs0.shape[1], 1), strict=True))
        rep = (lambda t: t.repeat(n, *([1] * (t.dim() - 1)))) if n > 1 else (lambda t: t)
        act, actk, rew, rewk = (rep(t) for t in (b.act, b.actk, b.rew, b.rewk))
        mask, obs1 = (rep(b.mask) if b.mask is not None else None), rep(b.obs1)
        out: dict[str, Tensor] = {}
        for name, loss in obj.losses.items():
            owned = [self.heads.get(f"{o}/{name}") for o in owners]
            head = _cat_params(owned, list(owned[0])) if owned[0] is not None else None  # type: ignore[arg-type]
            z4 = (zs["z0"], zs.get("z1"), zs.get("zk"), zs.get("zk1"))
            batch = AuxBatch(*z4, act, actk, rew, rewk, mask, obs1, head)
            for o, v in zip(owners, loss(batch, self.cfg.aux.lam).chunk(n), strict=True):
                out[f"{o}/{name}"] = v
        return out

    def _owner_input(self, owner: Owner, x: Tensor, names: list[str], b: TrainBatch) -> Tensor:
        """What ``owner``'s representation reads for the aux observations x (z0, z1, ... side by
        side): s alone, or for a critic with the action at its input [s, a_t], a_t the action of
        the observation's own transition (z0 and z1 with a_j, zk and zk1 with a_k)."""
        if owner == "actor":
            return x
        acts = [b.act if name in ("z0", "z1") else b.actk for name in names]
        return torch.cat([x, torch.cat(acts, 1) if len(acts) > 1 else acts[0]], -1)

    # --- gradients as the optimisers take them ------------------------------------------------

    def _grads_of(self, parts: list[tuple[Tensor, list[FlatParams]]]) -> list[list[Tensor]]:
        """Gradients of several losses' sums, each on its own sets (reaching nothing else), from
        one backward pass of their total: after the normaliser, laid out as the sets' buffers."""
        views = [[v for f in sets for v in f.params.values()] for _, sets in parts]
        total = sum((loss.sum() for loss, _ in parts), torch.zeros(()))
        raw = torch.autograd.grad(total, [v for vs in views for v in vs], allow_unused=True)
        out, i = [], 0
        for (_, sets), vs in zip(parts, views, strict=True):
            out.append(self._finish(sets, vs, raw[i : i + len(vs)]))
            i += len(vs)
        return out

    def _finish(self, sets: list[FlatParams], views: list[Tensor], raw: Any) -> list[Tensor]:
        grads = self.objective.norm.grads(
            [torch.zeros_like(v) if g is None else g for v, g in zip(views, raw, strict=True)]
        )
        flats, i = [], 0
        for f in sets:
            n = len(f.params)
            flats.append(f.flatten(grads[i : i + n]))
            i += n
        return flats


def _cat_params(ps: list[Params], keys: list[str]) -> Params:
    return {k: ps[0][k] for k in keys} if len(ps) == 1 else {k: torch.cat([p[k] for p in ps]) for k in keys}
