"""What a pack's update works on: the batch, the networks, the objective and the optimisers.

These are the agent's public parts. A gradient path (:mod:`roboaux_lab.agent.gradients`) is
built from them and reads nothing else of :class:`~roboaux_lab.agent.pack.PackAgent`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torch import Tensor

from roboaux_lab.agent.adam import StackedAdam
from roboaux_lab.agent.networks import init_actor, init_critic, kernel_keys, repr_keys
from roboaux_lab.config import Owner, RunConfig
from roboaux_lab.losses import AUX_LOSSES, NORMALISERS, AuxLoss, HeadShape, Normaliser
from roboaux_lab.losses.combine import combine_aux
from roboaux_lab.stacked import FlatParams, Params, flat_width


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

    def rows(self, a: int, b: int, pairs: bool) -> TrainBatch:
        """Members [a, b) as views (an aux group's share of the pack's batch); without ``pairs``
        the second transitions, their mask and obs_all are left out, as in a batch drawn
        without them (the draws are the same either way)."""
        if a == 0 and b == self.obs0.shape[0] and (pairs or self.obsk is None):
            return self

        def r(t: Tensor | None, keep: bool = True) -> Tensor | None:
            return None if t is None or not keep else t[a:b]

        return TrainBatch(
            self.obs0[a:b], self.obs1[a:b], r(self.obsk, pairs), r(self.obsk1, pairs),
            self.act[a:b], self.actk[a:b], self.rew[a:b], self.rewk[a:b], self.done[a:b],
            r(self.mask, pairs), r(self.obs_all, pairs),
        )  # fmt: skip


HEAD_SEED_OFFSET = 7_919


def aux_owners(cfg: RunConfig) -> list[Owner]:
    """The representations the aux losses actually train."""
    if not cfg.aux.losses:
        return []
    apply = "both" if cfg.fidelity.legacy_ignore_apply_to else cfg.aux.apply_to
    owners: list[Owner] = ["actor", "critic"] if apply == "both" else [apply]
    if cfg.fidelity.legacy_actor_aux_bug:
        # The actor-side graph trains a shallow copy's renamed representation (docs/fidelity.md).
        owners = [o for o in owners if o != "actor"]
    return owners


class Net:
    """One network's parameters as two flat buffers: the representation g and the rest."""

    def __init__(self, params: Params, requires_grad: bool, repr_buf: Tensor, head_buf: Tensor) -> None:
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


def _row_net(net: Net, a: int, b: int, requires_grad: bool) -> Net:
    """Members [a, b) of ``net`` as a Net on the same memory: its buffers are row slices, its
    parameters leaf views of them (an update through either is the other's)."""
    rows = {k: v.detach()[a:b].clone() for k, v in net.params.items()}  # written back unchanged
    return Net(rows, requires_grad, net.repr.flat[a:b], net.head.flat[a:b])


def _repr_part(p: Params) -> Params:
    return {k: v for k, v in p.items() if k.startswith("repr.")}


def _head_part(p: Params) -> Params:
    return {k: v for k, v in p.items() if not k.startswith("repr.")}


class PackNets:
    """The actor, the critic, their targets and the aux heads of S members, stacked.

    Banks hold the four representations side by side as ``repr_bank`` (4, S, P) in the order
    :data:`REPR_ROWS`, so one stacked pass runs all four (targets on s', online on s) and the
    online pair is one block for the aux step; each head sits next to its target:
    ``actor_bank`` (2, S, P) [actor', actor] and ``critic_bank`` (2, S, P) [critic, critic'].
    With the action at the critic's input (``net.critic_action = input``) the critic's
    representation is wider than the actor's and the four cannot stack: ``repr_bank`` is then
    one flat buffer of the four (S, P_i) blocks in the same order, each contiguous.
    """

    REPR_ROWS = ("actor_t", "actor", "critic", "critic_t")

    def __init__(self, cfg: RunConfig, obs_dim: int, act_dim: int, gens: list[torch.Generator]) -> None:
        net = cfg.net
        a0, c0 = init_actor(obs_dim, act_dim, net, gens), init_critic(obs_dim, act_dim, net, gens)
        s = self.members = len(gens)
        pa, pc = flat_width(_repr_part(a0)), flat_width(_repr_part(c0))
        shapes = [{k: v.shape for k, v in _repr_part(p).items()} for p in (a0, c0)]
        self.stacked_reprs = shapes[0] == shapes[1]
        """Whether the four representations stack as one (4, S, P) bank (the action enters the
        critic after its representation)."""
        if self.stacked_reprs:
            self.repr_bank = torch.zeros(4, s, pa)
            rb = list(self.repr_bank)
        else:
            self.repr_bank = torch.zeros(2 * s * (pa + pc))
            rb = [v.view(s, -1) for v in self.repr_bank.split([s * pa, s * pa, s * pc, s * pc])]
        self.actor_bank = torch.zeros(2, s, flat_width(_head_part(a0)))
        self.critic_bank = torch.zeros(2, s, flat_width(_head_part(c0)))
        ab, cb = self.actor_bank, self.critic_bank
        self.actor = Net(a0, True, rb[1], ab[1])
        self.critic = Net(c0, True, rb[2], cb[0])
        self.actor_t = Net(a0, False, rb[0], ab[0])
        self.critic_t = Net(c0, False, rb[3], cb[1])
        self.shape = HeadShape(net.width, act_dim, obs_dim, net.width, net.layer_norm)
        self.heads: dict[str, FlatParams] = {}  # "<owner>/<loss>" -> head parameters
        self._seeds = [g.initial_seed() for g in gens]

    def rows(self, a: int, b: int) -> PackNets:
        """Members [a, b) as a PackNets on the same memory (no copies), without heads: what an
        aux group of a mixed pack trains. Its banks are row slices, not contiguous across
        networks (the manual path gathers its owners' rows per step); with the action at the
        critic's input ``repr_bank`` is the whole pack's (it has no row layout)."""
        view = object.__new__(PackNets)
        view.members = b - a
        view.stacked_reprs = self.stacked_reprs
        view.repr_bank = self.repr_bank[:, a:b] if self.stacked_reprs else self.repr_bank
        view.actor_bank, view.critic_bank = self.actor_bank[:, a:b], self.critic_bank[:, a:b]
        view.actor, view.critic = _row_net(self.actor, a, b, True), _row_net(self.critic, a, b, True)
        view.actor_t = _row_net(self.actor_t, a, b, False)
        view.critic_t = _row_net(self.critic_t, a, b, False)
        view.shape = self.shape
        view.heads = {}
        view._seeds = self._seeds[a:b]
        return view

    def add_heads(self, losses: Mapping[str, AuxLoss], owners: list[Owner]) -> None:
        """Each owner's own head of every loss that has one (predict)."""
        # Heads draw from generators of their own, so that arms with one seed share the actor's and
        # critic's initialisation and every later noise draw (common random numbers across arms).
        head_gens = [torch.Generator().manual_seed(seed + HEAD_SEED_OFFSET) for seed in self._seeds]
        for owner in owners:
            for name, loss in losses.items():
                head = loss.init_head(self.shape, head_gens)
                if head is not None:
                    self.heads[f"{owner}/{name}"] = FlatParams(head)

    def owner(self, owner: Owner) -> Net:
        return self.actor if owner == "actor" else self.critic

    def owner_heads(self, owner: str) -> list[FlatParams]:
        return [h for key, h in self.heads.items() if key.startswith(owner + "/")]

    def soft_update(self, tau: float) -> None:
        self.actor_t.lerp_(self.actor, tau)
        self.critic_t.lerp_(self.critic, tau)


@dataclass
class Objective:
    """What the update minimises, beyond the networks: the aux losses, the normaliser, L2."""

    losses: dict[str, AuxLoss]
    norm: Normaliser
    owners: list[Owner]
    """The representations the aux losses train (:func:`aux_owners`)."""
    needs: set[str]
    """Which of z1, zk, zk1 some loss reads."""
    trains_repr: bool
    """Whether the aux step reaches the representations (predict alone did not, in the code)."""
    l2: dict[str, float]
    """Critic kernel -> c of c/2 ||W||^2 (2c for the representation's under legacy_dup_l2);
    empty when ``ddpg.critic_l2 = 0``."""
    weights: Mapping[str, float]
    aux_ratio: float

    @classmethod
    def of(cls, cfg: RunConfig, critic: Params) -> Objective:
        losses: dict[str, AuxLoss] = {n: AUX_LOSSES.get(n)() for n in cfg.aux.losses}
        norm = NORMALISERS.get(cfg.norm.name)(
            cfg.norm, legacy_initial_norm_shared=cfg.fidelity.legacy_initial_norm_shared
        )
        c = cfg.ddpg.critic_l2
        l2 = {k: c for k in kernel_keys(critic)} if c != 0 else {}  # c = 0: no term to compute
        if cfg.fidelity.legacy_dup_l2:
            for k in repr_keys(critic):
                if k in l2:
                    l2[k] = 2 * c  # the representation's variables listed twice (docs/fidelity.md)
        return cls(
            losses=losses,
            norm=norm,
            owners=aux_owners(cfg),
            needs=set().union(*(lo.needs for lo in losses.values())) if losses else set(),
            # predict alone never reached g in the released code (docs/fidelity.md)
            trains_repr=any(lo.trains_representation for lo in losses.values())
            or not cfg.fidelity.legacy_predict_head_only,
            l2=l2,
            weights=cfg.aux.weights,
            aux_ratio=cfg.norm.aux_ratio,
        )

    def combined(self, raw: dict[str, Tensor]) -> dict[Owner, Tensor]:
        """Each owner's aux loss from the raw terms {"<owner>/<loss>": (S,)}."""
        return {o: self.combine({k: v for k, v in raw.items() if k.startswith(o + "/")}) for o in self.owners}

    def combine(self, raw: dict[str, Tensor]) -> Tensor:
        return combine_aux(raw, self.norm, weights=self.weights, aux_ratio=self.aux_ratio)

    def critic_l2(self, critic: Params) -> Tensor | None:
        """c/2 ||W||^2 per member; None without L2 (adding zeros would give the same bits)."""
        total: Tensor | None = None
        for k, c in self.l2.items():
            w = critic[k]
            term = (w * w).sum((1, 2)) * (0.5 * c)
            total = term if total is None else total + term
        return total


@dataclass
class Optimisers:
    """The flat parameter sets each Adam steps, in its order, and the two Adams."""

    actor_sets: list[FlatParams]
    critic_sets: list[FlatParams]
    aux_sets: list[FlatParams]
    main: StackedAdam | None
    """Actor sets, then critic sets (None: an aux group's, whose main step is the pack's)."""
    aux: StackedAdam | None
    """The separate aux step's Adam (None: no aux loss, or aux.update = joint)."""

    @classmethod
    def of(cls, cfg: RunConfig, nets: PackNets, objective: Objective, main_step: bool = True) -> Optimisers:
        """The main step's Adam (unless not ``main_step``) and the aux step's (if it has sets)."""
        d, fid, joint = cfg.ddpg, cfg.fidelity, cfg.aux.update == "joint"
        actor_sets = nets.actor.parts + (nets.owner_heads("actor") if joint else [])
        critic_sets = nets.critic.parts + (nets.owner_heads("critic") if joint else [])
        main = None
        if main_step:
            rates = [(f.flat, d.actor_lr) for f in actor_sets] + [(f.flat, d.critic_lr) for f in critic_sets]
            main = StackedAdam(rates, d.adam_eps, fid.adam_tf_epsilon)
        lr = {"actor": d.actor_lr, "critic": d.actor_lr if fid.legacy_aux_lr_actor else d.critic_lr}
        groups: list[tuple[FlatParams, float]] = []
        if not joint:
            for owner in objective.owners:
                sets = [nets.owner(owner).repr] if objective.trains_repr else []
                groups += [(f, lr[owner]) for f in sets + nets.owner_heads(owner)]
        aux = None
        if groups:
            aux = StackedAdam([(f.flat, r) for f, r in groups], d.adam_eps, fid.adam_tf_epsilon)
        return cls(actor_sets, critic_sets, [f for f, _ in groups], main, aux)
