"""DDPG with robotic auxiliary losses for a pack of S members (thesis sections 2-4).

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

Where each part lives: :mod:`~roboaux_lab.agent.pack` (the agent, its update and persistence),
:mod:`~roboaux_lab.agent.parts` (networks, objective, optimisers), :mod:`~roboaux_lab.agent.gradients`
(steps 2 and 3, by autograd or by hand-written backward passes), :mod:`~roboaux_lab.agent.diagnostics`.
"""

from __future__ import annotations

from roboaux_lab.agent.pack import PackAgent
from roboaux_lab.agent.parts import TrainBatch, aux_owners

__all__ = ["PackAgent", "TrainBatch", "aux_owners"]
