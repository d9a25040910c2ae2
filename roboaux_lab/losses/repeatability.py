"""Repeatability: L_rep = mean_b[ m(dz_k - dz_j) sim(z_k - z_j) sim(a_k - a_j) ].

The distance m(dz_k - dz_j) is the code's (and Jonschkowski's); thesis eq. 10 prints a
similarity there, a typo.
"""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor

from roboaux_lab.losses.base import AUX_LOSSES, AuxBatch, NoHead
from roboaux_lab.losses.functional import Coefs, PairTerms, repeatability, repeatability_coefs


@AUX_LOSSES.register("repeat")
class Repeatability(NoHead):
    needs: ClassVar[frozenset[str]] = frozenset({"z1", "zk", "zk1"})

    def __call__(self, x: AuxBatch, lam: float) -> Tensor:
        assert x.z1 is not None and x.zk is not None and x.zk1 is not None
        return repeatability(x.z0, x.z1, x.a, x.zk, x.zk1, x.ak, lam, x.mask)

    def grad(self, t: PairTerms) -> tuple[Tensor, Coefs]:
        """The loss and its gradient as coefficients on the batch's shared differences."""
        return repeatability_coefs(t)
