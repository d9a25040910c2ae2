"""Gradient clipping (branch ``gradnorm``): raw losses, clipped gradients.

per_tensor (as coded, ``tf.clip_by_norm`` per variable): g <- g * min(1, C / ||g||);
global: every tensor of one step scaled by min(1, C / ||(g_1, ..., g_n)||). Norms are per member.
(Thesis eq. 12 writes g * C / ||g||^2, which the code never did.) Applies to the actor, critic
and aux gradients alike.
"""

from __future__ import annotations

from typing import ClassVar, Literal

import torch
from torch import Tensor

from roboaux_lab.losses.normalisers.base import NORMALISERS, Stateless


def _member_sq_norm(g: Tensor) -> Tensor:
    return g.reshape(g.shape[0], -1).square().sum(1)


def _scale(g: Tensor, factor: Tensor) -> Tensor:
    return g * factor.view(-1, *([1] * (g.dim() - 1)))


@NORMALISERS.register("clip")
class ClipNorm(Stateless):
    combine: ClassVar[Literal["ratio", "sum"]] = "ratio"

    def grads(self, grads: list[Tensor]) -> list[Tensor]:
        c = self.norm.clip_value
        if self.norm.clip_mode == "global":
            norm = torch.stack([_member_sq_norm(g) for g in grads]).sum(0).sqrt()
            factor = (c / norm.clamp(min=1e-12)).clamp(max=1.0)
            return [_scale(g, factor) for g in grads]
        return [_scale(g, (c / _member_sq_norm(g).sqrt().clamp(min=1e-12)).clamp(max=1.0)) for g in grads]
