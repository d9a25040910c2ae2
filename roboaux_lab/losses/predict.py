"""State prediction: s'_hat = Dense_obs(ReLU(LN(Dense_64([z, a])))), L = 1/2 sum (s~' - s'_hat)^2.

Not a robotic prior: a comparison task with parameters of its own (the head), one per owner.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, HeadShape
from roboaux_lab.losses.functional import prediction
from roboaux_lab.stacked import Params, block, dense_block, glorot, linear


@AUX_LOSSES.register("predict")
class Predict:
    needs: ClassVar[frozenset[str]] = frozenset()
    trains_representation: ClassVar[bool] = False

    def init_head(self, shape: HeadShape, gens: list[torch.Generator]) -> Params | None:
        p: Params = {}
        dense_block(p, "pred.h", shape.z_dim + shape.act_dim, shape.width, gens, shape.layer_norm)
        p["pred.out.w"] = glorot(shape.width, shape.obs_dim, gens)  # linear, default Glorot
        p["pred.out.b"] = torch.zeros(len(gens), 1, shape.obs_dim)
        return p

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.head is not None
        h = block(x.head, "pred.h", torch.cat([x.z0, x.a], -1))
        return prediction(linear(h, x.head["pred.out.w"], x.head["pred.out.b"]), x.obs1)

    def head_grad(self, out: Tensor, x: AuxBatch) -> tuple[Tensor, Tensor]:
        """The loss of the head's output ``out`` (..., B, obs) and d loss / d out = out - s~'
        (the manual aux step's closed form, agent/gradients/heads.py), a fresh tensor."""
        e = out - x.obs1  # one difference for both: (p - t)^2 has the bits of (t - p)^2
        return 0.5 * (e * e).sum((-2, -1)), e
