"""The manual aux step, of one aux group or of several that share one representation pass.

Each aux group of a mixed pack (:mod:`roboaux_lab.agent.groups`) trains its own members' rows.
Groups that can share (:func:`share_key`: the same owners, the same number of observation blocks,
both training the representation) run one stacked forward of their owners' representations over
all their members, each member on its own observations (tc's [obs0, obs1], caus's [obs0, obsk]:
parts on the member axis, :data:`backprop.Input`); then each group's closed-form dL/dz on its
members' slice (its own objective, heads, normaliser and term weights); one stacked backward; and
each group's gradient transform and Adam on its rows. Every product has the same rows per member
as alone and every reduction is per member, so a member's bits are those it gets alone.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from roboaux_lab.agent.diagnostics import grad_stats
from roboaux_lab.agent.gradients import backprop as bp
from roboaux_lab.agent.parts import TrainBatch
from roboaux_lab.losses.combine import stacked_slopes
from roboaux_lab.losses.functional import Coefs, PairTerms, add_coefs, z_grads
from roboaux_lab.stacked import Params, flat_views

if TYPE_CHECKING:
    from roboaux_lab.agent.gradients.manual import ManualPath


DRAWN = ["z0", "z1", "zk", "zk1"]
"""The blocks of a batch's obs_all, in the order they were drawn (train/batch.py)."""


def block_names(path: ManualPath) -> list[str]:
    """The observation blocks the aux step reads, in pass order: z0, then z1 / zk / zk1."""
    return ["z0"] + [z for z in DRAWN[1:] if z in path.objective.needs]


def share_key(path: ManualPath) -> Hashable | None:
    """Groups whose paths have equal keys can share a pass; None: this one runs alone (it trains
    only heads, so has no backward through the representation)."""
    obj = path.objective
    if path.optim.aux is None or not obj.trains_repr or not obj.owners:
        return None
    return tuple(obj.owners), len(block_names(path))


class AuxStep:
    """The aux step of ``paths`` (manual paths of disjoint rows with one :func:`share_key`)."""

    def __init__(self, paths: Sequence[ManualPath]) -> None:
        self.paths = list(paths)
        keys = {share_key(p) for p in self.paths}
        if len(self.paths) > 1 and (len(keys) != 1 or None in keys):
            raise ValueError(f"aux steps share a pass only with one share key, not {sorted(map(str, keys))}")
        self.blocks = [block_names(p) for p in self.paths]
        self.owners = [len(p.objective.owners) for p in self.paths]
        sizes = [k * p.members for k, p in zip(self.owners, self.paths, strict=True)]
        self.spans = [(sum(sizes[:i]), sum(sizes[: i + 1])) for i in range(len(sizes))]
        first = self.paths[0]
        if len(self.paths) == 1:  # alone: its own buffer and views, as before sharing existed
            self.g_owner, self.g_views = first.g_owner, first.g_owner_views
        else:  # the groups' owners' gradients, group-major (each group's owners stacked)
            self.g_owner = torch.zeros(sum(sizes), first.g_owner.shape[1])
            self.g_views = flat_views(self.g_owner, first.rshape)

    def _params(self) -> Params:
        if len(self.paths) == 1:
            p = self.paths[0]
            return p.owner_repr if p.owner_repr is not None else p._owner_views()
        # one gather of every group's owners' rows (weights move at every step: not cached)
        rows = [p.owner_bank[i] for p, k in zip(self.paths, self.owners, strict=True) for i in range(k)]
        return flat_views(torch.cat(rows), self.paths[0].rshape)

    def run(self, batches: Sequence[TrainBatch], record: bool) -> list[dict[str, Tensor]]:
        """Each path's aux step on its batch (its members' rows); each path's statistics."""
        paths = self.paths
        with torch.no_grad():
            params = self._params()
            xs = [_inputs(b, n) for b, n in zip(batches, self.blocks, strict=True)]
            if len({x.shape[1] for x in xs}) > 1:  # a stacked product needs one row count
                raise ValueError(f"a shared aux pass over batches of {[x.shape[1] for x in xs]} rows")
            parts = tuple(x for x, k in zip(xs, self.owners, strict=True) for _ in range(k))
            z, tape = bp.representation_fwd(params, parts if len(parts) > 1 else parts[0])
            train = paths[0].objective.trains_repr  # equal where paths share (share_key)
            g_z = torch.empty_like(z) if train else None  # each piece written in place
            closed = [
                _closed_form(p, b, names, z[lo:hi], None if g_z is None else g_z[lo:hi])
                for p, b, names, (lo, hi) in zip(paths, batches, self.blocks, self.spans, strict=True)
            ]
            if g_z is not None:
                bp.representation_bwd(params, tape, g_z, dict(self.g_views))
            g = [self.g_owner[lo:hi] if train else None for lo, hi in self.spans]
        return [_finish(p, c, gi, record) for p, c, gi in zip(paths, closed, g, strict=True)]


def _closed_form(path: ManualPath, b: TrainBatch, names: list[str], z: Tensor, g_z: Tensor | None) -> Tensor:
    """One group's loss values (loss, owner, member); its closed-form dL/dz written into ``g_z``
    (its slice of the pass) and its heads' gradients."""
    obj, s = path.objective, path.members
    owners, k = obj.owners, len(obj.owners)
    rows = b.obs0.shape[1]
    # owners on a leading axis (k, S, ...): the batch data broadcast over it, unrepeated
    zs = dict(zip(names, z.view(k, s, *z.shape[1:]).split(rows, 2), strict=True))
    t = PairTerms(
        zs["z0"], zs.get("z1"), zs.get("zk"), zs.get("zk1"),
        b.act, b.actk, b.rew, b.rewk, path.cfg.aux.lam, b.mask,
    )  # fmt: skip
    heads = path.heads
    in_heads = heads.forward(zs["z0"], b) if heads is not None else {}
    values, coefs = [], []
    for name, loss in obj.losses.items():
        value, c = (in_heads[name], None) if name in in_heads else loss.grad(t)  # type: ignore[attr-defined]
        values.append(value)
        coefs.append(c)
    stacked = torch.stack(values)  # (loss, owner, member)
    assert path.term_weights is not None
    slopes = stacked_slopes(stacked, path.loss_names, list(owners), obj.norm, path.term_weights).unsqueeze(-1)
    total: Coefs = {}
    for li, c in enumerate(coefs):
        if c is not None:
            add_coefs(total, c, slopes[li])
    head_slopes = {n: slopes[path.loss_names.index(n)] for n in in_heads}
    if g_z is not None:
        g4 = g_z.view(k, s, len(names) * rows, -1)
        z_grads(t, total, {zn: g4[:, :, i * rows : (i + 1) * rows] for i, zn in enumerate(names)})
        if heads is not None:  # the heads' dL/dz0 joins the closed forms'
            heads.backward(head_slopes, g4[:, :, :rows])
    elif heads is not None:
        heads.backward(head_slopes, None)
    return stacked


def _finish(path: ManualPath, values: Tensor, g_owner: Tensor | None, record: bool) -> dict[str, Tensor]:
    """One group's gradient transform and Adam step on its rows, and its statistics."""
    optim, heads = path.optim, path.heads
    assert optim.aux is not None
    with torch.no_grad():
        # the owners' representations' (none where only heads train)
        flats = list(g_owner.split(path.members)) if g_owner is not None else []
        flats = path._normalised(optim.aux_sets, flats if heads is None else heads.flats(flats))
        optim.aux.step(flats)
    stats: dict[str, Tensor] = {}
    if record:
        for li, name in enumerate(path.loss_names):
            stats.update({f"aux/{o}/{name}": values[li, i] for i, o in enumerate(path.objective.owners)})
        stats.update(grad_stats("grads/aux", flats, optim.aux_sets))
    return stats


def _inputs(b: TrainBatch, names: list[str]) -> Tensor:
    """The normalised observations of ``names`` side by side on the batch axis."""
    rows = b.obs0.shape[1]
    if b.obs_all is not None and names == DRAWN[: len(names)] and b.obs_all.shape[1] >= len(names) * rows:
        return b.obs_all[:, : len(names) * rows]  # a prefix of the drawn blocks (a view, no copy)
    obs = {"z0": b.obs0, "z1": b.obs1, "zk": b.obsk, "zk1": b.obsk1}
    parts = [t for t in (obs[z] for z in names) if t is not None]
    return torch.cat(parts, 1) if len(parts) > 1 else parts[0]
