"""Adaptive parameter-space noise (Plappert et al. 2018; baselines AdaptiveParamNoiseSpec).

The acting policy is mu with every dense kernel and bias perturbed by N(0, sigma^2) (LayerNorm
parameters are copied), re-drawn at each episode start. Every ``noise_adapt_interval`` train
steps a second perturbed copy is drawn and d = sqrt(mean_{batch,dims}(mu(s) - mu~(s))^2) is
measured on a replay batch: sigma /= coef if d > desired, else sigma *= coef. Each member draws
from its own generator, so a member's noise is the same alone or in a pack.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from roboaux_lab.agent.networks import actor
from roboaux_lab.stacked import Params, is_perturbable


class PackParamNoise:
    def __init__(self, members: int, initial: float, desired: float, coef: float) -> None:
        self.sigma = np.full(members, initial)
        self.desired, self.coef = desired, coef

    @staticmethod
    def _keys(p: Params) -> list[str]:
        return [k for k in p if is_perturbable(k)]

    def draw(self, p: Params, s: int, gen: torch.Generator) -> dict[str, Tensor]:
        """Member s's perturbation {key: sigma * eps} from one draw of its generator."""
        keys = self._keys(p)
        sizes = [p[k][s].numel() for k in keys]
        flat = torch.randn(sum(sizes), generator=gen) * float(self.sigma[s])
        return {k: c.view(p[k].shape[1:]) for k, c in zip(keys, flat.split(sizes), strict=True)}

    def perturb_member(self, p: Params, pert: Params, s: int, gen: torch.Generator) -> None:
        """Re-draw member s's acting policy in place (at its episode start)."""
        noise = self.draw(p, s, gen)
        with torch.no_grad():  # written in place: no autograd graph, no temporaries
            for k, v in p.items():
                if k in noise:
                    torch.add(v[s], noise[k], out=pert[k][s])
                else:
                    pert[k][s].copy_(v[s])

    def adapt(self, p: Params, obs: Tensor, gens: list[torch.Generator], active: np.ndarray) -> np.ndarray:
        """One adaptation on normalised obs (S, B, D); returns the distances d (S,)."""
        noises = [self.draw(p, s, g) for s, g in enumerate(gens)]
        adaptive = {
            k: v + torch.stack([n[k] for n in noises]) if is_perturbable(k) else v for k, v in p.items()
        }
        d = (actor(p, obs) - actor(adaptive, obs)).square().mean((1, 2)).sqrt().numpy().astype(np.float64)
        grow = np.where(d > self.desired, 1.0 / self.coef, self.coef)
        self.sigma = np.where(active, self.sigma * grow, self.sigma)
        return d
