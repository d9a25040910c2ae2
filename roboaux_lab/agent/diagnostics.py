"""What an update reports beyond its losses: gradient sizes, per-aux-term gradients, health.

Every function returns per-member (S,) tensors, summed by the train loop without a host sync.
Key names and meanings: docs/metrics.md.
"""

from __future__ import annotations

import torch
from torch import Tensor

from roboaux_lab.agent.networks import repr_keys
from roboaux_lab.agent.parts import Objective, PackNets
from roboaux_lab.config import Owner
from roboaux_lab.stacked import FlatParams, const, flat_views


def health(critic: Tensor, actor: Tensor) -> Tensor:
    """0 per member while both losses are finite, NaN once either is not. Summed over a cycle
    it flags divergence; x * 0 cannot overflow, where a sum of huge finite losses could."""
    zero = const(0.0, critic)
    return torch.addcmul(critic * zero, actor, zero)


def grad_stats(prefix: str, flats: list[Tensor], sets: list[FlatParams]) -> dict[str, Tensor]:
    """mean |g| over the flat gradient (the code's grads/*, figure 8) and its L2 norm, per member."""
    flat = torch.cat(flats, 1) if len(flats) > 1 else flats[0]
    count = sum(sum(f.sizes.values()) for f in sets)  # the padding holds zeros
    return {prefix: flat.abs().sum(1) / count, f"{prefix}_l2": flat.norm(dim=1)}


def per_term(
    raw: dict[str, Tensor],
    objective: Objective,
    nets: PackNets,
    rl: dict[Owner, tuple[list[FlatParams], list[Tensor]]],
) -> dict[str, Tensor]:
    """Per aux term: the L2 norm of its gradient on its owner's g and the cosine with the RL
    gradient there (the thesis' open question of why joint losses fail).

    ``raw`` are the terms {"<owner>/<loss>": (S,)} with autograd's graph; ``rl`` each owner's
    sets and the applied flat RL gradients on them (the main step's).
    """
    out: dict[str, Tensor] = {}
    views = {
        owner: {
            id(v): g
            for f, flat in zip(sets, flats, strict=True)
            for v, g in zip(f.params.values(), flat_views(flat, f.shapes).values(), strict=True)
        }
        for owner, (sets, flats) in rl.items()
    }
    for key, value in raw.items():
        owner: Owner = "actor" if key.startswith("actor/") else "critic"
        p = nets.owner(owner).params
        params = [p[k] for k in repr_keys(p)]
        term = objective.combine({key: value})
        if objective.norm.combine == "ratio":
            term = term / len(objective.losses)  # its share of the owner's mean over tasks
        g = torch.autograd.grad(term.sum(), params, retain_graph=True, allow_unused=True)
        flat = _flat([torch.zeros_like(q) if gi is None else gi for q, gi in zip(params, g, strict=True)])
        ref = _flat([views[owner][id(q)] for q in params])
        norm = flat.norm(dim=1)
        out[f"grads/aux/{key}_l2"] = norm
        out[f"grads/aux/{key}_cos"] = (flat * ref).sum(1) / (norm * ref.norm(dim=1)).clamp(min=1e-30)
    return out


def _flat(ts: list[Tensor]) -> Tensor:
    return torch.cat([t.reshape(t.shape[0], -1) for t in ts], 1)
