"""Repeatability: L_rep = mean_b[ m(dz_k - dz_j) sim(z_k - z_j) sim(a_k - a_j) ].

The distance m(dz_k - dz_j) is the code's (and Jonschkowski's); thesis eq. 10 prints a
similarity there, a typo.
"""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, NoHead
from roboaux_lab.losses.functional import repeatability, repeatability_grad


@AUX_LOSSES.register("repeat", aliases=("repeatability",))
class Repeatability(NoHead):
    needs: ClassVar[frozenset[str]] = frozenset({"z1", "zk", "zk1"})

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.z1 is not None and x.zk is not None and x.zk1 is not None
        return repeatability(x.z0, x.z1, x.a, x.zk, x.zk1, x.ak, lam, x.mask)

    def grad(self, x: AuxBatch, lam: float) -> tuple[Tensor, dict[str, Tensor]]:
        """The loss and its analytic gradient w.r.t. each z it reads."""
        assert x.z1 is not None and x.zk is not None and x.zk1 is not None
        value, *gs = repeatability_grad(x.z0, x.z1, x.a, x.zk, x.zk1, x.ak, lam, x.mask)
        return value, dict(zip(("z0", "z1", "zk", "zk1"), gs, strict=True))
