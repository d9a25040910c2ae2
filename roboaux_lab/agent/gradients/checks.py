"""What the hand-written passes implement, checked against a config before they train it.

The manual path's formulas hold for one network shape and for normalisers and losses that give
their derivatives. Anything else would get wrong gradients without an error, so
:func:`manual_refusal` says why it cannot train a config and the agent refuses it loudly:

* the normaliser must give ``main_slope``, ``aux_slope`` and ``grads`` (every registered one does,
  most derived by autograd from ``main`` / ``aux``);
* a loss with a closed form (``grad``) may read only z0, z1, zk, zk1 (``functional.PairTerms``);
* the networks that :mod:`roboaux_lab.agent.networks` builds for ``cfg.net`` must have the
  implemented layout (Dense -> [LayerNorm] -> ReLU blocks ``repr.i``, the actor's ``pi``, the
  critic's block ``q.h`` on [z, a] and its output ``q.out``), and the same forward: a probe runs
  both on random parameters, so a changed activation, order or action entry point is caught.

Config fields and what the manual path does with them: ``net.width``, ``net.depth``,
``net.layer_norm``, ``net.init`` (initial values only) implemented; ``net.critic_action = input``
refused (the four representations no longer stack); ``ddpg.critic_l2 = 0`` skips the L2 term;
``aux.update = joint`` main step on autograd; losses without a closed form (``grad``, or
``head_grad`` for a head: agent/gradients/heads.py probes those): aux step on autograd; the
per-epoch diagnostics
(``loop.diag_every_epoch``) on autograd; every other field acts outside the gradients
(optimisers, sampling, normaliser constants) and is shared by both paths.
"""

from __future__ import annotations

import torch

from roboaux_lab.agent.gradients import backprop as bp
from roboaux_lab.agent.networks import actor, critic, init_actor, init_critic
from roboaux_lab.config import NetConfig, RunConfig
from roboaux_lab.losses import AUX_LOSSES, NORMALISERS
from roboaux_lab.stacked import Params

CLOSED_FORM_INPUTS = frozenset({"z1", "zk", "zk1"})
_OBS, _ACT, _ROWS = 3, 2, 5  # the probe's sizes


def manual_refusal(cfg: RunConfig) -> str | None:
    """None if ``ddpg.backprop = manual`` computes ``cfg``'s gradients right; else why not."""
    norm = NORMALISERS.get(cfg.norm.name)
    missing = [m for m in ("main_slope", "aux_slope", "grads") if not callable(getattr(norm, m, None))]
    if missing:
        return f"normaliser {cfg.norm.name!r} has no {', '.join(missing)}"
    for name in cfg.aux.losses:
        loss = AUX_LOSSES.get(name)
        if hasattr(loss, "grad") and not loss.needs <= CLOSED_FORM_INPUTS:
            extra = sorted(loss.needs - CLOSED_FORM_INPUTS)
            return f"aux loss {name!r} reads {extra}, which the closed-form aux step does not provide"
    return network_refusal(cfg.net)


def _layout(net: NetConfig, head: list[str]) -> list[str]:
    ln = ["ln_g", "ln_b"] if net.layer_norm else []
    block = ["w", "b", *ln]
    keys = [f"repr.{i}.{k}" for i in range(net.depth) for k in block]
    return keys + [f"{h}.{k}" for h in head for k in (block if h == "q.h" else ["w", "b"])]


def network_refusal(net: NetConfig) -> str | None:
    """None if the networks built for ``net`` are the ones the hand-written passes implement."""
    if net.critic_action != "after_repr":
        return (f"net.critic_action = {net.critic_action}: the hand-written passes implement the action "
                "entering the critic after its representation")  # fmt: skip
    gens = [torch.Generator().manual_seed(i) for i in range(2)]
    a, c = init_actor(_OBS, _ACT, net, gens), init_critic(_OBS, _ACT, net, gens)
    for what, p, head in (("actor", a, ["pi"]), ("critic", c, ["q.h", "q.out"])):
        if list(p) != _layout(net, head):
            return f"the {what}'s layers {list(p)} are not the implemented {_layout(net, head)}"
    if c["q.h.w"].shape[1] != net.width + _ACT:
        return "the action does not enter the critic after its representation"
    g = torch.Generator().manual_seed(0)
    a, c = (_randomised(p, g) for p in (a, c))
    x = torch.randn(2, _ROWS, _OBS, generator=g)
    act = torch.rand(2, _ROWS, _ACT, generator=g) * 2 - 1
    with torch.no_grad():
        mu = bp.actor_head_fwd(a, bp.representation_fwd(a, x)[0])
        z = bp.representation_fwd(c, x)[0]
        q = bp.critic_head_fwd(c, torch.cat([z, act], -1))[0]
        for what, mine, ref in (("actor", mu, actor(a, x)), ("critic", q, critic(c, x, act))):
            if not torch.allclose(mine, ref, rtol=1e-4, atol=1e-4):
                return f"the {what}'s forward differs from the one the hand-written passes implement"
    return None


def _randomised(p: Params, g: torch.Generator) -> Params:
    """O(1) random values everywhere (initial LayerNorm and output weights would hide a change)."""
    return {k: torch.randn(v.shape, generator=g) for k, v in p.items()}
